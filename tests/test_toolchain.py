"""Toolchain and layout contract (issue 2) and the nrv_msgs interfaces (issue 5).

Uses the colcon build that `make test` just made (ros2_ws/install); builds it with
`make setup` only when it is missing. Everything that needs the workspace overlay runs in a
subprocess with the environment of `. scripts/env.sh`, so the tests also hold when pytest is
started without sourcing anything.
"""
from __future__ import annotations

import ast
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
WS = ROOT / 'ros2_ws'
INSTALL = WS / 'install'

PY_PKGS = ('nrv_sim', 'nrv_timers', 'nrv_design', 'nrv_ros')
ALL_PKGS = PY_PKGS + ('nrv_msgs',)
# The executables `ros2 run <pkg> <exe>` must find (the contract of issues 2 and 5).
EXPECTED_EXES = {
    'nrv_sim': {'sim': 'nrv_sim.ros.sim_node:main', 'recorder': 'nrv_sim.ros.recorder_node:main'},
    'nrv_timers': {'timers': 'nrv_timers.ros.timer_node:main'},
    'nrv_design': {'design': 'nrv_design.ros.design_node:main'},
    'nrv_ros': {},   # a library: the ROS layer the nodes share
}
HELP_TIMEOUT_S = 60


def declared_console_scripts(pkg: str) -> dict[str, str]:
    """console_scripts declared in ros2_ws/src/<pkg>/setup.py: {name: 'module:func'}."""
    tree = ast.parse((WS / 'src' / pkg / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'setup':
            for kw in node.keywords:
                if kw.arg == 'entry_points':
                    entry_points = ast.literal_eval(kw.value)
                    out = {}
                    for spec in entry_points.get('console_scripts', []):
                        name, target = (s.strip() for s in spec.split('=', 1))
                        out[name] = target
                    return out
    return {}


DECLARED = [(pkg, exe) for pkg in PY_PKGS for exe in sorted(declared_console_scripts(pkg))]


@pytest.fixture(scope='module')
def ws_env(ros_domain_id) -> dict[str, str]:
    """Environment of the project with the built workspace sourced (builds it if missing)."""
    if not (INSTALL / 'setup.bash').exists() or not all(
            (INSTALL / p).is_dir() for p in ALL_PKGS):
        build = subprocess.run(['make', '-C', str(ROOT), 'setup'], capture_output=True,
                               text=True, timeout=1800)
        assert build.returncode == 0, f'make setup failed:\n{build.stdout}\n{build.stderr}'
    out = subprocess.run(
        ['bash', '-c', '. scripts/env.sh && env -0'], cwd=ROOT, capture_output=True,
        timeout=60, check=True).stdout.decode()
    env = dict(item.split('=', 1) for item in out.split('\0') if '=' in item)
    assert env['ROS_DOMAIN_ID'] == str(ros_domain_id)
    return env


def run_py(env, code: str, cwd=None, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run([env.get('VIRTUAL_ENV', sys.prefix) + '/bin/python', '-c', code],
                          cwd=cwd or '/', env=env, capture_output=True, text=True,
                          timeout=timeout)


# --- default environment ---------------------------------------------------------------------

def test_default_ros_environment(ros_domain_id):
    rng = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')
    assert rng, 'ROS_AUTOMATIC_DISCOVERY_RANGE must be set in tests'
    if 'NRV_EXPECT_DISCOVERY_RANGE' in os.environ:  # set by the test below
        assert rng == os.environ['NRV_EXPECT_DISCOVERY_RANGE']
    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id)
    assert 1 <= ros_domain_id <= 101
    # children inherit both
    child = subprocess.run(
        [sys.executable, '-c', 'import os; print(os.environ["ROS_DOMAIN_ID"], '
                               'os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"])'],
        capture_output=True, text=True, timeout=60, check=True)
    assert child.stdout.split() == [str(ros_domain_id), rng]


def test_conftest_defaults_discovery_range_and_picks_a_domain():
    """Without ROS_AUTOMATIC_DISCOVERY_RANGE, the conftest sets LOCALHOST; a user value stays;
    a concurrent run gets a different domain id (lock files)."""
    env = {k: v for k, v in os.environ.items() if k != 'ROS_AUTOMATIC_DISCOVERY_RANGE'}
    test_id = f'{Path(__file__).name}::test_default_ros_environment'
    for user_value, expected in ((None, 'LOCALHOST'), ('SUBNET', 'SUBNET')):
        if user_value:
            env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = user_value
        env['NRV_EXPECT_DISCOVERY_RANGE'] = expected
        r = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                            test_id], cwd=Path(__file__).parent, env=env,
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout + r.stderr


def test_concurrent_runs_get_different_domain_ids(ros_domain_id):
    code = ('import sys; sys.path.insert(0, %r); import conftest; '
            'print(conftest._claim_domain_id()[0])' % str(Path(__file__).parent))
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       timeout=60, check=True)
    other = int(r.stdout.strip())
    assert 1 <= other <= 101 and other != ros_domain_id


def test_default_discovery_range_is_localhost_when_unset():
    """make exports ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the user set it."""
    env = {k: v for k, v in os.environ.items() if k != 'ROS_AUTOMATIC_DISCOVERY_RANGE'}
    env.pop('MAKEFLAGS', None)
    env.pop('MFLAGS', None)
    out = subprocess.run(['make', '-s', '-C', str(ROOT), 'help'], env=env,
                         capture_output=True, text=True, timeout=60, check=True).stdout
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST' in out
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    out = subprocess.run(['make', '-s', '-C', str(ROOT), 'help'], env=env,
                         capture_output=True, text=True, timeout=60, check=True).stdout
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET' in out


# --- layout ----------------------------------------------------------------------------------

@pytest.mark.parametrize('pkg', PY_PKGS)
def test_ament_python_package_links_to_top_level_code(pkg):
    src = WS / 'src' / pkg
    link = src / pkg
    assert link.is_symlink(), f'{link} must be a symlink to the top-level {pkg}/'
    assert os.readlink(link) == f'../../../{pkg}'
    assert link.resolve() == (ROOT / pkg).resolve()
    for f in ('package.xml', 'setup.py', 'setup.cfg', f'resource/{pkg}'):
        assert (src / f).is_file(), f'missing {src / f}'
    cfg = (src / 'setup.cfg').read_text()
    assert f'install_scripts=$base/lib/{pkg}' in cfg
    assert f'script_dir=$base/lib/{pkg}' in cfg


@pytest.mark.parametrize('pkg', ALL_PKGS)
def test_package_xml_is_valid(pkg):
    from catkin_pkg.package import parse_package
    p = parse_package(str(WS / 'src' / pkg / 'package.xml'))  # validates, e.g. the e-mail
    assert p.name == pkg
    assert p.package_format == 3
    build_type = p.get_build_type()
    if pkg == 'nrv_msgs':
        assert build_type == 'ament_cmake'
        assert 'rosidl_interface_packages' in [g.name for g in p.member_of_groups]
    else:
        assert build_type == 'ament_python'
        exec_deps = {d.name for d in p.exec_depends}
        assert {'rclpy', 'nrv_msgs', 'std_msgs'} <= exec_deps
        # every ROS/NRV package a module imports is declared (tests/test_layers.py checks all)


@pytest.mark.parametrize('pkg', PY_PKGS)
def test_declared_executables_match_the_contract(pkg):
    declared = declared_console_scripts(pkg)
    for exe, target in EXPECTED_EXES[pkg].items():
        assert declared.get(exe) == target, f'{pkg}: console script {exe} = {target}'


# --- the built workspace ---------------------------------------------------------------------

def test_ament_index_resolves_every_package(ws_env):
    code = (
        'import json\n'
        'from ament_index_python import get_package_prefix, get_package_share_directory, '
        'get_resources\n'
        f'pkgs = {list(ALL_PKGS)!r}\n'
        'res = get_resources("packages")\n'
        'print(json.dumps({p: [get_package_prefix(p), get_package_share_directory(p), '
        'res.get(p)] for p in pkgs}))\n')
    r = run_py(ws_env, code)
    assert r.returncode == 0, r.stderr
    found = json.loads(r.stdout)
    for pkg in ALL_PKGS:
        prefix, share, res_prefix = found[pkg]
        assert Path(prefix) == INSTALL / pkg
        assert Path(share) == INSTALL / pkg / 'share' / pkg
        assert Path(res_prefix) == INSTALL / pkg
        assert (Path(share) / 'package.xml').is_file()


@pytest.mark.parametrize('pkg', PY_PKGS)
def test_installed_code_is_the_top_level_code(ws_env, pkg):
    """Symlink install: the package imported through the overlay is the repo's code."""
    r = run_py(ws_env, f'import os, {pkg}; print(os.path.realpath({pkg}.__file__))')
    assert r.returncode == 0, r.stderr
    assert Path(r.stdout.strip()).is_relative_to((ROOT / pkg).resolve())


@pytest.mark.parametrize('pkg,exe', DECLARED)
def test_executable_is_installed_where_ros2_run_looks(pkg, exe, ws_env):
    path = INSTALL / pkg / 'lib' / pkg / exe
    assert path.is_file() and os.access(path, os.X_OK), f'{path} missing or not executable'


@pytest.mark.parametrize('pkg,exe', DECLARED)
def test_executable_help_exits_zero(pkg, exe, ws_env):
    """`ros2 run <pkg> <exe> --help` equivalent: the installed console script."""
    path = INSTALL / pkg / 'lib' / pkg / exe
    r = subprocess.run([str(path), '--help'], cwd='/', env=ws_env, capture_output=True,
                       text=True, timeout=HELP_TIMEOUT_S)
    assert r.returncode == 0, (
        f'{pkg}/{exe} --help exited {r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}')
    assert r.stdout.strip(), f'{pkg}/{exe} --help printed nothing'


def test_nrv_console_script_is_installed(ws_env):
    """`nrv` (pip install -e . of the root pyproject) is on the venv's PATH."""
    assert shutil.which('nrv', path=ws_env['PATH']) is not None


def test_optimize_help_from_repo_root():
    """`python -m nrv_design.optimize --help` works from the repo root in the venv, no overlay."""
    env = {k: v for k, v in os.environ.items()
           if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH')}
    r = subprocess.run([sys.executable, '-m', 'nrv_design.optimize', '--help'], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=HELP_TIMEOUT_S)
    assert r.returncode == 0, f'stdout:\n{r.stdout}\nstderr:\n{r.stderr}'
    assert 'usage' in r.stdout.lower()


# --- nrv_msgs --------------------------------------------------------------------------------

# Field contract of the interfaces (issue 5): name -> ROS type.
MSG_FIELDS = {
    'VehicleState': {
        'header': 'std_msgs/Header', 't_s': 'double', 'altitude_m': 'double',
        'velocity_mps': 'double', 'flight_path_angle_rad': 'double', 'downrange_m': 'double',
        'mach': 'double', 'reynolds_per_m': 'double', 'q_pa': 'double', 'ax_g': 'double',
        'ca': 'double', 'ca_min': 'double', 'ca_max': 'double', 'ca_nom': 'double', 'phase': 'uint8',
        'gswitch_closed': 'boolean', 'seq': 'uint64', 'exchange': 'boolean'},
    'TimerSettings': {
        'threshold_g': 'double', 't_sep_s': 'double', 't_cd_s': 'double',
        'design_id': 'string', 'design_hash': 'string', 'run_id': 'string'},
    'TimerStatus': {
        'header': 'std_msgs/Header', 'state': 'uint8', 'locked': 'boolean',
        't_arm_s': 'double', 't_sep_fire_s': 'double', 't_cd_fire_s': 'double',
        'next_wakeup_s': 'double', 'watch_level_g': 'double', 'watch_direction': 'int8',
        'settings': 'nrv_msgs/TimerSettings', 'seq': 'uint64', 'last_input_seq': 'uint64',
        'last_input_t_s': 'double', 'n_commands': 'uint64', 'clock_tick_s': 'double',
        'settings_version': 'uint64'},
    'TimerCommand': {
        'header': 'std_msgs/Header', 'command': 'uint8', 't_fire_s': 'double',
        'seq': 'uint64'},
    'FlightEvent': {
        'header': 'std_msgs/Header', 'name': 'string', 't_s': 'double',
        'altitude_m': 'double', 'velocity_mps': 'double', 'q_pa': 'double',
        'mach': 'double', 'detail': 'string'},
    'FlightSummary': {
        'header': 'std_msgs/Header', 'json': 'string', 'touchdown': 'boolean',
        'fault': 'boolean'},
}
MSG_CONSTANTS = {
    'VehicleState': {'PHASE_FULL_VEHICLE': 0, 'PHASE_NOSE': 1, 'PHASE_DROGUE': 2,
                     'PHASE_MAIN': 3, 'PHASE_LANDED': 4},
    'TimerStatus': {'STATE_SAFE': 0, 'STATE_ARMED': 1, 'STATE_SEPARATED': 2,
                    'STATE_CHUTE': 3},
    'TimerCommand': {'SEPARATION': 1, 'CHUTE_DEPLOY': 2},
}

ROUNDTRIP_CODE = r'''
import json, math, sys
import nrv_msgs.msg as M
from nrv_msgs.srv import LoadTimerSettings
from rclpy.serialization import serialize_message, deserialize_message

spec = json.loads(sys.argv[1])
report = {"fields": {}, "constants": {}, "roundtrip": {}}

def fill(msg, k=1.0):
    """Set every field to a distinctive non-default value."""
    for name, typ in msg.get_fields_and_field_types().items():
        cur = getattr(msg, name)
        if typ == "double":
            setattr(msg, name, k * 1.25 + len(name))
        elif typ in ("uint8", "uint64"):
            setattr(msg, name, 3 if typ == "uint8" else 2**40 + 7)
        elif typ == "int8":
            setattr(msg, name, -1)
        elif typ == "boolean":
            setattr(msg, name, True)
        elif typ == "string":
            setattr(msg, name, "x-" + name + "-\u00b5")
        elif typ == "std_msgs/Header":
            cur.stamp.sec, cur.stamp.nanosec, cur.frame_id = 12, 345000000, "nrv"
        else:
            fill(cur, k + 1)
    return msg

for name in spec["fields"]:
    cls = getattr(M, name)
    report["fields"][name] = cls.get_fields_and_field_types()
    report["constants"][name] = {c: getattr(cls, c) for c in spec["constants"].get(name, {})}
    m = fill(cls())
    back = deserialize_message(serialize_message(m), cls)
    report["roundtrip"][name] = back == m

# NaN / inf survive CDR (TimerStatus uses them for "not yet" / "no wake-up")
st = M.TimerStatus(t_cd_fire_s=math.nan, next_wakeup_s=math.inf)
back = deserialize_message(serialize_message(st), M.TimerStatus)
report["nan_inf"] = math.isnan(back.t_cd_fire_s) and math.isinf(back.next_wakeup_s)

req = LoadTimerSettings.Request(settings=fill(M.TimerSettings()))
resp = LoadTimerSettings.Response(accepted=True, reason="ok")
report["srv"] = {
    "request": LoadTimerSettings.Request.get_fields_and_field_types(),
    "response": LoadTimerSettings.Response.get_fields_and_field_types(),
    "roundtrip": deserialize_message(serialize_message(req), LoadTimerSettings.Request) == req
                 and deserialize_message(serialize_message(resp), LoadTimerSettings.Response) == resp,
}
print(json.dumps(report))
'''


def test_nrv_msgs_import_and_roundtrip(ws_env):
    spec = json.dumps({'fields': MSG_FIELDS, 'constants': MSG_CONSTANTS})
    r = subprocess.run([ws_env['VIRTUAL_ENV'] + '/bin/python', '-c', ROUNDTRIP_CODE, spec],
                       cwd='/', env=ws_env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    for name, fields in MSG_FIELDS.items():
        assert rep['fields'][name] == fields, name
        assert rep['roundtrip'][name], f'{name} does not survive serialization'
    for name, consts in MSG_CONSTANTS.items():
        assert rep['constants'][name] == consts, name
    assert rep['nan_inf']
    assert rep['srv']['request'] == {'settings': 'nrv_msgs/TimerSettings'}
    assert rep['srv']['response'] == {'accepted': 'boolean', 'reason': 'string'}
    assert rep['srv']['roundtrip']


def test_msg_definitions_installed_for_bag_schemas():
    """The .msg texts are installed (the MCAP recorder embeds them as ros2msg schemas)."""
    share = INSTALL / 'nrv_msgs' / 'share' / 'nrv_msgs'
    for name in MSG_FIELDS:
        assert (share / 'msg' / f'{name}.msg').is_file()
    assert (share / 'srv' / 'LoadTimerSettings.srv').is_file()
