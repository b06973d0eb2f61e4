"""Detections in, pose out: the single-camera localizer (``localize``), the multi-camera rig (``rig``) and the
per-marker poses and ranging of seed 002 (``tag_ranging``). The modules are imported on use: this package imports
none."""
