"""Data files installed with relight: the shipped face model (face_model.npz)."""
