//! File formats: g2o (2D/3D), TORO (2D/3D), TUM trajectories.
