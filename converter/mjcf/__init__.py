"""MuJoCo MJCF generation: tet splitting, materials, the model writer."""
