"""The data model and its wire form: messages, codec, JSON Schemas, geometry, error codes."""
