"""The params service: named parameter sets, durable updates, and the param-set message per role."""
