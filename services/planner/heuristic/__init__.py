"""Cost-to-go: the step tables, what step costs charge at least, and the terrain guide."""
