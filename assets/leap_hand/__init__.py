"""LEAP Hand (right): URDF + hand config."""
