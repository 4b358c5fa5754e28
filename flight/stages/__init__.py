"""The flight software's stages: one per box of the graph (the estimators, the observer, the
controller, the allocator), each with typed inputs and outputs and its own fault policy; a node
only decodes, calls and encodes (nodes/wiring.py says which topic feeds which field)."""
