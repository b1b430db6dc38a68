"""Security for deployments beyond loopback: certificates, access-control rules and per-identity Zenoh configs."""
