"""ros2 launch nrv_sim nrv_flight.launch.py [ca_before:=min ca_after:=max design:=FILE rate_factor:=1 record:=true live:=true sample_rate_hz:=200 ...]

The NRV closed loop on a ROS 2 Jazzy install (what `nrv fly` does on the PyPI machines):
starts the timer, design, simulator and (record:=true, the default) recorder nodes. The
simulator reads nrv_sim_params.yaml (installed next to this file) and the launch arguments;
with a recorder it waits for the recorder's readiness handshake, so the bag holds the whole
flight. `ros2 launch nrv_sim nrv_flight.launch.py --show-args` lists the arguments.

End and exit status: the launch ends when the flight is over (the simulator exited 0 and,
when recording, the recorder exited 0 with a complete bag) and `ros2 launch` exits 0. A node
that fails (the simulator or recorder exits non-zero, the design is refused, the timer dies)
makes the launch shut down and `ros2 launch` exit 1, with the reason in the log.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from nrv_sim.options import HARDWARE_OPTIONS
from nrv_timers.core import CLOCK_FIELDS
from nrv_sim.ros.live_tee import PRIVATE_DIR_PREFIX  # removed with the socket by the live node

#: the hardware model beyond the tick -> the simulator's option: it flies the g-switch and its
#: accelerometer and records the whole model in the summary (as nrv fly does); the timer node
#: takes its clock's fields as parameters
HARDWARE = {k: opt for k, opt in HARDWARE_OPTIONS.items() if k != 'clock_tick_s'}
CLOCK = [k for k in CLOCK_FIELDS if k != 'clock_tick_s']

#: (name, default, description): every `nrv fly` option a launch user needs
ARGUMENTS = [
    ('ca_before', 'nominal', 'C_A before separation: nominal|min|max'),
    ('ca_after', 'nominal', 'C_A after separation: nominal|min|max'),
    ('ca_history', '', 'tabulated C_A history CSV (overrides ca_before/ca_after)'),
    ('mission', '', 'mission YAML (default: the paper NRV)'),
    ('gamma0_deg', '', 'entry flight-path angle [deg] (default: the mission, or the design file)'),
    ('density_scale', '1.0', 'atmosphere density factor'),
    ('design', '', 'design file (nrv-design/2) for the design node; default: the mission timer settings'),
    ('force', 'false', 'push a design whose predicted worst case fails'),
    ('threshold_g', '', 'g-switch threshold [g] given by hand (design node)'),
    ('t_sep_s', '', 'separation delay [s] given by hand (design node)'),
    ('t_cd_s', '', 'chute delay [s] given by hand (design node)'),
    ('rate_factor', '0.0', 'pacing: 0 = as fast as possible, 1 = real time'),
    ('lockstep_dt_s', '0.0', 'full lockstep frame [s] (0 = event-driven)'),
    ('state_rate_hz', '100.0', 'vehicle state rate in sim time [Hz]'),
    ('state_mode', 'interpolate', 'interpolate|exact'),
    ('stop', 'touchdown', 'end of the run: touchdown|chute|separation'),
    ('heartbeat_timeout_s', '1.25', 'a node whose heartbeat is silent this long [s, wall] is a fault (raise it on a heavily loaded machine)'),
    ('clock_tick_s', '0.001', 'timer resolution [s]'),
    ('clock_drift_ppm', '0.0', 'timer clock drift [ppm] (hardware model)'),
    ('threshold_offset_g', '0.0', 'g-switch closing level minus the threshold [g]'),
    ('dwell_s', '0.0', 'g-switch dwell before it latches [s]'),
    ('sample_rate_hz', '0.0', 'sampled accelerometer rate [Hz] (0 = continuous analog g-switch)'),
    ('noise_sigma_g', '0.0', 'accelerometer noise per sample, 1-sigma [g] (needs sample_rate_hz)'),
    ('bias_g', '0.0', 'accelerometer bias [g]'),
    ('seed', '0', 'accelerometer noise seed'),
    ('summary_out', '', 'write the flight summary JSON here'),
    ('record', 'true', 'start the recorder (and wait for its readiness handshake)'),
    ('bag', 'bags/nrv_launch', 'bag directory of the recorder (never overwritten)'),
    ('live', 'false', 'serve the topics to Foxglove (live node, fed by the recorder when recording; the flight '
                      'never waits on it)'),
    ('live_port', '8765', 'port of the live server'),
    ('live_host', '127.0.0.1', 'address of the live server (loopback unless you say otherwise)'),
]


def _setup(context):
    v = {name: LaunchConfiguration(name).perform(context) for name, _d, _h in ARGUMENTS}
    record = v['record'].strip().lower() in ('true', '1', 'yes')
    params = os.path.join(get_package_share_directory('nrv_sim'), 'launch', 'nrv_sim_params.yaml')

    def flag(name, *names):
        out = []
        for n in (name,) + names:
            if v[n] != '':
                out += ['--' + n.replace('_', '-'), v[n]]
        return out

    gamma0 = v['gamma0_deg']
    if v['design'] and not gamma0:
        import json
        try:   # the design's entry angle is part of the design (as nrv fly does)
            g = json.loads(open(v['design']).read())['flight_spec']['entry']['gamma0_deg']
            gamma0 = str(float(g)) if isinstance(g, (int, float)) else ''
        except (OSError, ValueError, KeyError, TypeError):
            pass
    timers = Node(package='nrv_timers', executable='timers', name='timers', output='screen',
                  parameters=[{'clock_tick_s': v['clock_tick_s'], **{k: v[k] for k in CLOCK}}])
    hw_args = [a for k, opt in HARDWARE.items() for a in (opt, v[k])]
    design = Node(package='nrv_design', executable='design', name='design', output='screen',
                  arguments=flag('mission', 'design', 'threshold_g', 't_sep_s', 't_cd_s') + ['--clock-tick-s', v['clock_tick_s']]
                  + (['--gamma0-deg', gamma0] if gamma0 else [])
                  + (['--force'] if v['force'].lower() in ('true', '1', 'yes') else []))
    sim_params = {k: v[k] for k in ('ca_before', 'ca_after', 'ca_history', 'mission', 'density_scale', 'rate_factor',
                                    'lockstep_dt_s', 'state_rate_hz', 'state_mode', 'stop', 'heartbeat_timeout_s',
                                    'summary_out')}
    if gamma0:
        sim_params['gamma0_deg'] = gamma0
    sim_params['wait_for_recorder'] = record
    sim = Node(package='nrv_sim', executable='sim', name='sim', output='screen', parameters=[params, sim_params],
               arguments=hw_args)
    actions = [timers, design, sim]
    live = v['live'].strip().lower() in ('true', '1', 'yes')
    # recording: the live node serves what the recorder writes (the recorder's tee over a Unix
    # socket, nrv_sim/ros/live_tee.py; no extra DDS reader); otherwise it subscribes over DDS
    tee = None
    if live and record:
        import tempfile
        tee = os.path.join(tempfile.mkdtemp(prefix=PRIVATE_DIR_PREFIX), 'tee.sock')
    if record:
        recorder = Node(package='nrv_sim', executable='recorder', name='recorder', output='screen',
                        arguments=['--bag', v['bag'], '--exit-when-complete'] + (['--design', v['design']] if v['design'] else [])
                        + (['--mission', v['mission']] if v['mission'] else [])
                        + (['--live-tee', tee] if tee else []))
        actions.append(recorder)

    def failed(name):
        def on_exit(event, ctx):
            if event.returncode not in (0, -2, -15) or (name == 'sim' and event.returncode != 0):
                raise RuntimeError(f'the {name} node failed (exit {event.returncode}): see its log above')
            if name == ('recorder' if record else 'sim'):
                return [EmitEvent(event=Shutdown(reason='the flight is over'
                                                 + (' and the bag is complete' if record else '')))]
            return None
        return on_exit

    for node, name in list(zip(actions, ('timers', 'design', 'sim', 'recorder'))):
        actions.append(RegisterEventHandler(OnProcessExit(target_action=node, on_exit=failed(name))))
    if live:    # not watched: its death never ends the flight
        actions.append(Node(package='nrv_sim', executable='live', name='nrv_live', output='screen',
                            arguments=['--port', v['live_port'], '--host', v['live_host']]
                            + (['--from-recorder', tee] if tee else [])))
    return actions


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(n, default_value=d, description=h) for n, d, h in ARGUMENTS]
                             + [OpaqueFunction(function=_setup)])
