"""Every recorded input, read: image folders, videos and bags as frame sources (``sources``), read ahead or newest
first (``frame_readers``), the robot's sensor streams (``streams``) and omniview tours (``tours``). The readers do
not depend on the estimators (an import contract). The modules are imported on use: this package imports none."""
