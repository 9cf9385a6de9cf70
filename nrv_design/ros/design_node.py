"""ROS 2 design node (``ros2 run nrv_design design`` / ``python -m nrv_design.ros.design_node``).

Gets the timer settings of the flight, checks them, pushes them into the timer node through
``/nrv/load_timer_settings`` (``call_async``), reports the response and publishes what was
pushed on the latched ``/nrv/timer_settings`` (the simulator starts when the timer has loaded
exactly that).

Where the settings come from (first that applies):
1. ``--design FILE``: a design file, schema ``nrv-design/2`` (``nrv_sim.designfile.load_design``;
   timer settings, predicted worst-case q range and deployment heights, provenance data hash).
   A design made with other data (its data hash differs from the mission's) is refused.
2. ``--optimize``: runs the optimiser (``python -m nrv_design.optimize``) -- when available.
3. ``--threshold-g/--t-sep-s/--t-cd-s`` over the mission's default timer settings.

Check: a design's predicted worst case (from the design file, or an offline batch over the C_A
bound corners min/max, max/min, min/min, max/max and nominal with the timer's 1 ms tick) must
meet the recovery criteria; otherwise the design is refused unless ``--force``. Settings given
by hand (3.) are pushed as given (they are the experiment) unless ``--check-corners``: the
paper's settings fail the min/max and max/min corners (q 752 / 2474 psf), which is the point
of the worst-case design.

Run identity: the node's run id (``run_id`` parameter / ``--run-id``, else ``NRV_RUN_ID``, which
``nrv fly`` sets; else none) is in the settings it pushes and publishes (``TimerSettings.run_id``)
and in its heartbeat (``run_id=<id>``); a timer of another run refuses the settings (exit 4, the
timer's reason names both runs). Without a run id the settings are untagged (accepted by any timer).

Exit status: 0 after a clean shutdown following an accepted push (or ``--exit-after-push``);
2 bad input; 3 design refused by this node (criteria / data hash); 4 refused by the timer node;
5 timer service not available in time.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

from rclpy.node import Node
import rclpy.logging
from rclpy.executors import SingleThreadedExecutor
from rclpy.clock import Clock, ClockType
from rclpy.task import Future

from nrv_ros import common as rc
from nrv_sim.errors import InputError
from nrv_timers.core import SettingsError, TimerSettings, validate_settings
from nrv_timers.options import add_timer_options, settings_from_args
from nrv_sim.designfile import design_point, load_design
from nrv_sim.hardware import HardwareModel
from nrv_sim.criteria import criteria_check
from nrv_sim.history import BoundSelect
from nrv_sim.config import DEFAULT_MISSION, load_mission

NODE_NAME = "design"
CORNERS = (("min", "max"), ("max", "min"), ("min", "min"), ("max", "max"), ("nominal", "nominal"))


@dataclasses.dataclass(frozen=True)
class Pushed:
    """What the design node pushes: the timer settings (``nrv_timers.core.TimerSettings``) and where
    they came from: the data hash they were designed with, the design file's verified prediction
    (``predicted_pass``, None when there is none) and its re-flown worst cases (``verified``)."""

    settings: TimerSettings
    data_hash: str = ""
    predicted_pass: bool | None = None
    verified: dict | None = None


class DesignRefused(Exception):
    pass


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="design", description="NRV design node: load or make the timer settings, "
                                 "check them against the recovery criteria and push them into the timer node.")
    ap.add_argument("--mission", default=None, help="mission file (default: the paper's NRV)")
    ap.add_argument("--aero-full", default=None, metavar="CSV")
    ap.add_argument("--aero-nose", default=None, metavar="CSV")
    ap.add_argument("--chute", default=None, metavar="YAML")
    ap.add_argument("--design", default=None, metavar="FILE", help="design file to push")
    ap.add_argument("--optimize", action="store_true", help="run the optimiser (python -m nrv_design.optimize "
                    "--method M) and push its design")
    ap.add_argument("--optimize-method", choices=("certified", "paper"), default="certified",
                    help="the optimiser's method for --optimize (default certified)")
    ap.add_argument("--optimize-out", default="out/design.json", metavar="FILE",
                    help="where --optimize writes its design file (default out/design.json)")
    add_timer_options(ap, default_text="the mission file's")
    ap.add_argument("--gamma0-deg", type=float, default=None, help="entry angle for the check (default: mission)")
    ap.add_argument("--design-id", default=None, help="identifier sent with the settings")
    ap.add_argument("--clock-tick-s", type=float, default=0.001, help="timer resolution assumed by the check (default 0.001)")
    ap.add_argument("--no-check", dest="check", action="store_false", help="skip the predicted-worst-case check")
    ap.add_argument("--check-corners", action="store_true",
                    help="also check settings given on the command line / mission defaults against the offline C_A "
                         "bound corners (about 7 s; refused when a corner fails, unless --force). Design files are "
                         "always checked with their own predicted worst case.")
    ap.add_argument("--force", action="store_true", help="push even when the predicted worst case violates the criteria")
    ap.add_argument("--service-timeout-s", type=float, default=60.0, help="wait this long for the timer's service (default 60)")
    ap.add_argument("--exit-after-push", action="store_true", help="exit once the settings were accepted (default: keep serving the latched settings)")
    ap.add_argument("--run-id", default=None, help="this run's identity, carried by the settings (default $NRV_RUN_ID, "
                    "set by nrv fly; else none: untagged settings): a timer of another run refuses them")
    return ap


# ----------------------------------------------------------------------------- design sources
def predicted_pass(mission, pred: dict):
    """Does a design file's predicted worst case (q range, deployment heights) meet the criteria?"""
    if not isinstance(pred, dict):
        return None
    if "all_pass" in pred:
        return bool(pred["all_pass"])
    c = mission.criteria
    ok = True
    if pred.get("q_min_pa") is not None:
        ok &= float(pred["q_min_pa"]) >= c.q_deploy_min_pa
    if pred.get("q_max_pa") is not None:
        ok &= float(pred["q_max_pa"]) <= c.q_deploy_max_pa
    for k in ("h_deploy_q_max_m", "h_deploy_q_min_m", "h_deploy_min_m"):
        if pred.get(k) is not None:
            ok &= float(pred[k]) - c.ground_altitude_m >= c.deploy_altitude_min_m
    return bool(ok)


def verify_worst_case(mission, doc: dict, path: str) -> dict:
    """Re-fly the design file's worst-case histories (nrv_design.worstcase.verify_design): a file
    whose predicted q range or pass/fail is not what its own histories give is refused."""
    from nrv_design.worstcase import verify_design  # lazy: keeps numba (the flight kernel) off start-up
    try:
        return verify_design(mission, doc, path)
    except InputError as e:
        raise DesignRefused(f"design {path} does not stand on its worst case: {e}") from None


def load_design_settings(path: str, mission) -> "Pushed":
    p = Path(path)
    if not p.is_file():
        raise InputError(path, None, None, "no such design file")
    try:
        doc = load_design(path, mission)     # schema nrv-design/2; refuses other data (hash)
    except InputError as e:
        if e.field and str(e.field).startswith("provenance.") and "match" in e.reason:
            raise DesignRefused(f"design {path} was made with other data: {e}") from None
        raise
    verified = verify_worst_case(mission, doc, path)
    t = design_point(doc)
    out = Pushed(TimerSettings(t["threshold_g"], t["t_sep_s"], t["t_cd_s"], str(doc.get("design_id") or p.stem)),
                 data_hash=doc["provenance"]["data_hash"], predicted_pass=verified["all_pass"], verified=verified)
    if out.data_hash and out.data_hash != mission.data_hash():
        raise DesignRefused(f"design {path} was made with other data: data hash {str(out.data_hash)[:12]} != "
                            f"{mission.data_hash()[:12]} of the current vehicle/aero/chute data")
    return out


def predict_corners(mission, settings: TimerSettings, gamma0_deg, tick_s: float) -> dict:
    """Offline batch over the C_A bound corners; the worst lane decides."""
    from nrv_sim.flight import fly_lanes  # lazy: keeps numba (the flight kernel) off start-up
    n = len(CORNERS)
    r = fly_lanes(mission, n, history=BoundSelect([c[0] for c in CORNERS], [c[1] for c in CORNERS]),
                  gamma0_deg=gamma0_deg, threshold_g=settings.threshold_g, t_sep_s=settings.t_sep_s,
                  t_cd_s=settings.t_cd_s, hardware=HardwareModel(clock_tick_s=tick_s), stop="touchdown")
    dep, td = r.state("chute_deploy"), r.state("touchdown")
    cases = []
    for i, (b, a) in enumerate(CORNERS):
        c = criteria_check(mission, dep["q_pa"][i], dep["altitude_m"][i], td["velocity_mps"][i],
                           bool(r.happened("chute_deploy")[i]), bool(r.happened("touchdown")[i]))
        cases.append({"ca_before": b, "ca_after": a, "all_pass": c["all_pass"],
                      "q_psf": c["q_at_deployment"]["value_psf"], "h_ft": c["deployment_altitude"]["value_ft"],
                      "touchdown_fps": c["touchdown_speed"]["value_fps"]})
    return {"all_pass": all(c["all_pass"] for c in cases), "cases": cases}


def run_optimizer(mission_path, out, method="certified") -> str:
    """Run the default optimisation as its command does (``python -m nrv_design.optimize --quiet``,
    a child process: a node does not import a tool) and return the design file it wrote."""
    import subprocess
    argv = [sys.executable, "-m", "nrv_design.optimize", "--quiet", "--method", method, "--out", str(out)]
    argv += ["--mission", str(mission_path)] if mission_path else []
    r = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        last = (r.stderr.strip().splitlines() or [f"exit status {r.returncode}"])[-1]
        raise InputError(None, "--optimize", None, f"the optimiser failed: {last}")
    return str(out)


def resolve(args):
    """(the settings to push as a :class:`Pushed`, check report or None). Raises InputError / DesignRefused."""
    for name in ("threshold_g", "t_sep_s", "t_cd_s", "gamma0_deg"):
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise InputError(None, "--" + name.replace("_", "-"), v, "not finite")
    mission = load_mission(args.mission or DEFAULT_MISSION, aero_full=args.aero_full, aero_nose=args.aero_nose, chute=args.chute)
    if args.design:
        s = load_design_settings(args.design, mission)
    elif args.optimize:
        path = run_optimizer(args.mission, args.optimize_out, args.optimize_method)     # the default optimisation, as the CLI runs it
        print(f"design: the optimiser wrote {path}", file=sys.stderr, flush=True)
        s = load_design_settings(path, mission)
    else:
        td = mission.timer
        given = any(getattr(args, k) is not None for k in ("threshold_g", "t_sep_s", "t_cd_s"))
        base = TimerSettings(td.threshold_g, td.t_sep_s, td.t_cd_s, "command-line" if given else "mission-defaults")
        try:
            s = Pushed(settings_from_args(args, base), data_hash=mission.data_hash())
        except SettingsError as e:
            raise InputError(None, e.field, e.value, e.reason) from None
    if args.design_id:
        s = dataclasses.replace(s, settings=dataclasses.replace(s.settings, design_id=args.design_id))
    if not s.data_hash:
        s = dataclasses.replace(s, data_hash=mission.data_hash())
    report = None
    if args.check:
        if s.predicted_pass is not None:
            v = s.verified or {}
            report = {"all_pass": bool(s.predicted_pass),
                      "source": "design file" + (f", worst-case histories re-flown: q_max {v['max']['reflown_psf']:.1f} psf, "
                                                 f"q_min {v['min']['reflown_psf']:.1f} psf" if "max" in v else "")}
        elif args.design or args.optimize or args.check_corners:
            try:
                validate_settings(s.settings)
                report = predict_corners(mission, s.settings, args.gamma0_deg, args.clock_tick_s)
                report["source"] = "offline C_A bound corners"
            except SettingsError as e:
                # invalid settings: let the timer node refuse them (and log why)
                report = {"all_pass": None, "source": f"not checked: {e}"}
    return s, report


# ----------------------------------------------------------------------------- the node
class DesignNode(Node):
    """Pushes one set of timer settings into the timer node and then serves them latched on
    /nrv/timer_settings. The push is a state machine driven by the executor (a 20 Hz wall
    timer): wait for the service, ``call_async``, check the response, publish. :attr:`done`
    completes with the exit status when the push failed (4 refused, 5 no service) or, with
    ``exit_after_push``, after it succeeded; otherwise the node keeps spinning until shut down.
    The settings come from :func:`resolve` (a plain function: no ROS). ``run_id`` (None: the
    ``run_id`` parameter's default is ``NRV_RUN_ID``) tags the settings (``TimerSettings.run_id``)
    and the heartbeat."""

    def __init__(self, settings: "Pushed", service_timeout_s: float = 60.0, exit_after_push: bool = False,
                 run_id: str | None = None, **node_kw):
        from nrv_msgs.msg import TimerSettings as TimerSettingsMsg  # lazy: keeps rclpy off start-up
        from nrv_msgs.srv import LoadTimerSettings  # lazy: keeps rclpy off start-up
        super().__init__(NODE_NAME, **node_kw)
        self.s = settings
        self.service_timeout_s = float(service_timeout_s)
        self.exit_after_push = bool(exit_after_push)
        self.LoadTimerSettings = LoadTimerSettings
        p = rc.declare_parameters(self, {"run_id": (str, rc.env_run_id() if run_id is None else run_id)})
        self.guard = rc.RunGuard(self, p["run_id"].strip())
        t = settings.settings
        self.msg = TimerSettingsMsg(threshold_g=float(t.threshold_g), t_sep_s=float(t.t_sep_s), t_cd_s=float(t.t_cd_s),
                                    design_id=str(t.design_id), design_hash=str(settings.data_hash or ""),
                                    run_id=self.guard.run_id)
        self.hb = rc.Heartbeat(self, NODE_NAME, info=lambda: "pushed" if self.pushed else "", guard=self.guard)
        self.pub = self.create_publisher(TimerSettingsMsg, rc.T_SETTINGS, rc.qos(rc.T_SETTINGS))
        self.cli = self.create_client(LoadTimerSettings, rc.S_LOAD)
        self.done = Future()
        self.pushed = False
        self.fut = None
        self.t0 = time.monotonic()
        self.t_pushed = None
        self.step_timer = self.create_timer(0.05, self.step, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def finish(self, code: int):
        if not self.done.done():
            self.done.set_result(code)

    def step(self):
        """One step of the push (executor thread)."""
        log = self.get_logger()
        now = time.monotonic()
        if self.done.done():
            return
        if self.pushed:
            if self.exit_after_push and now - self.t_pushed > 0.5:
                self.finish(0)
            return
        if self.fut is None:
            if self.cli.service_is_ready():
                self.fut = self.cli.call_async(self.LoadTimerSettings.Request(settings=self.msg))
            elif now - self.t0 > self.service_timeout_s:
                log.error(f"timer service {rc.S_LOAD} not available after {self.service_timeout_s:g} s")
                self.finish(5)
            return
        if not self.fut.done():
            if now - self.t0 > self.service_timeout_s + 10:
                log.error("no response from the timer service")
                self.finish(5)
            return
        resp = self.fut.result()
        s, msg = self.s, self.msg
        if not resp.accepted:
            log.error(f"timer REFUSED design {s.settings.design_id!r}: {resp.reason}")
            self.finish(4)
            return
        log.info(f"timer ACCEPTED design {s.settings.design_id!r}: threshold {msg.threshold_g:g} g, t_sep {msg.t_sep_s:g} s, "
                 f"t_cd {msg.t_cd_s:g} s")
        self.pub.publish(msg)
        self.pushed, self.t_pushed = True, now


def check_and_report(args, logger):
    """Resolve and check the settings (no ROS); (settings, None) or (None, exit status)."""
    try:
        s, report = resolve(args)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return None, 2
    except DesignRefused as e:
        logger.error(f"design REFUSED: {e}")
        return None, 3
    t = s.settings
    logger.info(f"design {t.design_id!r}: threshold {t.threshold_g:g} g, t_sep {t.t_sep_s:g} s, "
                f"t_cd {t.t_cd_s:g} s, data hash {str(s.data_hash)[:12]}")
    if report is not None:
        logger.info(f"predicted worst case ({report.get('source')}): "
                    f"{'PASS' if report['all_pass'] else ('FAIL' if report['all_pass'] is False else 'n/a')}"
                    + ("; " + "; ".join(f"{c['ca_before']}/{c['ca_after']}: q {c['q_psf'] if c['q_psf'] is None else round(c['q_psf'], 1)} psf "
                                        f"{'pass' if c['all_pass'] else 'FAIL'}" for c in report.get("cases", [])) if report.get("cases") else ""))
        if report["all_pass"] is False:
            if args.force:
                logger.warning("predicted worst case violates the recovery criteria: pushing anyway (--force)")
            else:
                logger.error("design REFUSED: its predicted worst case violates the recovery criteria (use --force to push anyway)")
                return None, 3
    return s, None


def main(argv=None) -> int:
    """Init, resolve/check the settings, spin the node (push, then serve), shut down."""
    # the check (a batch of flights) or the optimiser (minutes) before the spin: SIGINT/SIGTERM
    # interrupt it at once (KeyboardInterrupt); the stop handlers from the node on
    args = rc.init_node_process(argv, build_parser(), "nrv_design.ros.design_node", stop_handlers=False)
    node, ex = None, SingleThreadedExecutor()
    code = 0
    try:
        try:
            s, code = check_and_report(args, rclpy.logging.get_logger(NODE_NAME))
            rc.install_stop_handlers()
        except KeyboardInterrupt:
            s, code = None, 0
        if s is not None:
            node = DesignNode(s, args.service_timeout_s, args.exit_after_push, run_id=args.run_id)
            ex.add_node(node)
            rc.spin(ex, node, node.done)          # until done, or SIGINT/SIGTERM (exit 0)
            code = node.done.result() if node.done.done() else 0
    finally:
        rc.teardown(node, ex, destroy_dds=False)
    rc.exit_now(code)       # without DDS's destruction of the node (rc.exit_now: a hang seen in CI)
    return code


if __name__ == "__main__":
    sys.exit(rc.main_entry(main))
