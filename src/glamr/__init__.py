"""glamr: global human motion and camera recovery from dynamic-camera video (GLAMR, CVPR 2022)."""
__version__ = "0.1.0"
