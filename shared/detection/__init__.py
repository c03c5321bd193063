"""2D detection of the six categories: the detector stage in front of FS-Net (docs/detection.md)."""
