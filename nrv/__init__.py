"""The ``nrv`` command (floor 2, the top): ``nrv fly`` (the ROS 2 closed loop), ``nrv replay``,
``nrv analyze``, ``nrv salvage``, ``nrv check``. The only package that imports both nrv_sim and
nrv_design's tools; nothing of the project imports it.
"""
