"""Cost-to-go: the step tables, what step costs charge at least, the terrain guide, and the cell grid it and the
admissible heuristic find distances on."""
