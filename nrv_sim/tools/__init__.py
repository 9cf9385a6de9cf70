"""nrv_sim's tool floor: ``python -m nrv_sim fly`` (cli), ``python -m nrv_sim.montecarlo``,
the aero build-up command and its calibration, documentation figures, plots, the bag analysis
(``nrv analyze``). Never imports rclpy; nothing below this floor imports it."""
