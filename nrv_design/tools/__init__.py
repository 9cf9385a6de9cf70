"""nrv_design's tool floor (plots of the design space: sensitivity and structure maps). The
design command itself stays at ``nrv_design/optimize.py`` (``python -m nrv_design.optimize``)."""
