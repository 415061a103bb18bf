"""Pictures of swarms: the paper's panels from sweep results, and snapshots of one frame."""
