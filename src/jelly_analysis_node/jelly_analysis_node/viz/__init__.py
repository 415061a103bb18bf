"""Live views: rerun logging of the twin (sim and observed) and its recordings."""
