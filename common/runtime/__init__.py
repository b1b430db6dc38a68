"""The Zenoh runtime: sessions, the service base, clients, the router, durable files, Rerun sinks."""
