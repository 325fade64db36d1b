"""The arm on MuJoCo: its URDF (from config/rehab.yaml), a MuJoCo plant and its driver node."""
