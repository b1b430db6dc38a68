"""The terrain service: point clouds in, a versioned elevation map with normals out (DESIGN section 8)."""
