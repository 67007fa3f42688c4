"""RGB-D views -> the localized bin -> the bin-frame point cloud the networks read."""
