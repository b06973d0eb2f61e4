"""Where tracked frames go besides a trajectory file: a pose bag (``pose_bag``), the live Foxglove view and its MCAP
recording (``foxglove_view``), the rerun 3D view (``viz``), and annotated images (``annotate``). The modules are
imported on use: this package imports none."""
