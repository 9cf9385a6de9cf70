"""Worst-case records: the C_A history and adversary parameters that give a design's extreme q
at chute deployment, as data a design file carries, and their re-flight.

A :class:`WorstCase` is what the design stands on: "this admissible C_A history (and these
bounded adversary parameters) gives q = q_pa at deployment with these timer settings". It is
stored in the design file (``worst_case.max`` / ``worst_case.min``, and ``worst_case.hmin``, the
lowest deployment altitude, in certified designs); :func:`refly` flies it again
with the exact-event integrator and :func:`verify_design` checks that the file's ``predicted``
block is what the histories really give (an edited or forged prediction is refused with the
reason).

History specs are the ``describe()`` dicts of the history classes (nrv_sim.history,
nrv_design.history_ext) restricted to one lane; :func:`nrv_sim.history.history_from_spec` rebuilds them.

Adversary parameters (all optional; absent = nominal):
  density_scale (x), mass_scale (x), velocity0_offset_mps, gamma0_offset_deg,
  clock_drift_ppm, threshold_offset_g.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from nrv_sim import units as u
from nrv_sim.errors import InputError, short_repr
from nrv_sim.history import History, history_from_spec, one_lane_spec

from .core import Design, fly
from .history_ext import stack  # importing it also registers the bang-bang spec kind
from nrv_sim.hardware import HardwareModel
from nrv_sim.flight import criteria_check

SENSES = ("max", "min")
#: the tolerance within which a re-flown worst case must reproduce the recorded q [psf]
REFLY_TOL_PSF = 0.1
#: integrator tolerance of the re-flight (and of the recorded q)
REFLY_RTOL = 1e-10
ADVERSARY_LIMITS = {            # physical ranges a design file may ask for
    "density_scale": (0.5, 1.5),
    "mass_scale": (0.5, 1.5),
    "velocity0_offset_mps": (-1000.0, 1000.0),
    "gamma0_offset_deg": (-5.0, 5.0),
    "clock_drift_ppm": (-1e4, 1e4),
    "threshold_offset_g": (-10.0, 10.0),
}


@dataclass
class WorstCase:
    sense: str                        # "max" or "min" (q at deployment), "hmin" (lowest deployment)
    q_pa: float                       # q at chute deployment
    altitude_m: float                 # deployment altitude (above sea level)
    history: dict                     # a history spec (see history_from_spec)
    adversary: dict = field(default_factory=dict)
    source: str = ""                  # which method found it ("ocp", "search", "bang_bang", "boundary", ...)
    events_s: dict = field(default_factory=dict)   # armed, separation, chute_deploy (s since the start)
    extra: dict = field(default_factory=dict)

    @property
    def q_psf(self):
        return u.pa_to_psf(self.q_pa)

    def to_dict(self) -> dict:
        return {"sense": self.sense, "q_pa": self.q_pa, "q_psf": self.q_psf, "altitude_m": self.altitude_m,
                "altitude_ft": u.m_to_ft(self.altitude_m), "source": self.source, "history": self.history,
                "adversary": dict(self.adversary), "events_s": dict(self.events_s), "rtol": REFLY_RTOL,
                **({"extra": self.extra} if self.extra else {})}


# ----------------------------------------------------------------------------- adversary
def check_adversary(adv, where="design file", name="adversary") -> dict:
    if not isinstance(adv, dict):
        raise InputError(where, name, short_repr(adv), "expected an object")
    out = {}
    for k, v in adv.items():
        if k not in ADVERSARY_LIMITS:
            raise InputError(where, f"{name}.{k}", v, f"unknown adversary parameter (expected one of "
                                                      f"{', '.join(ADVERSARY_LIMITS)})")
        lo, hi = ADVERSARY_LIMITS[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            raise InputError(where, f"{name}.{k}", v, f"must be a number within [{lo:g}, {hi:g}]")
        out[k] = float(v)
    return out


def fly_args(mission, design: Design, adversaries) -> dict:
    """Per-lane keyword arguments of nrv_design.core.fly for designs flown with adversary parameters."""
    advs = list(adversaries)
    V0 = mission.initial.velocity_mps
    g = lambda k, d: np.array([a.get(k, d) for a in advs], float)  # noqa: E731
    return {"gamma0_deg": design.gamma0_deg + g("gamma0_offset_deg", 0.0),
            "t_sep_s": design.t_sep_s, "t_cd_s": design.t_cd_s, "threshold_g": design.threshold_g,
            "density_scale": g("density_scale", 1.0), "mass_scale": g("mass_scale", 1.0),
            "velocity0_mps": V0 + g("velocity0_offset_mps", 0.0),
            "hardware": [HardwareModel(clock_drift_ppm=a.get("clock_drift_ppm", 0.0),
                                       threshold_offset_g=a.get("threshold_offset_g", 0.0)) for a in advs],
            "n": len(advs)}


# ----------------------------------------------------------------------------- re-flight
def refly(mission, design: Design, histories, adversaries=None, rtol=REFLY_RTOL) -> list[dict]:
    """Fly one lane per (history, adversary) to chute deployment with the exact-event integrator.

    Returns per lane {q_pa, q_psf, altitude_m, events_s {armed, separation, chute_deploy}}
    (q_pa NaN when the chute never deployed)."""
    hs = list(histories)
    advs = list(adversaries) if adversaries is not None else [{}] * len(hs)
    fl = fly(mission, stack(hs), rtol=rtol, stop="chute", **fly_args(mission, design, advs))
    out = []
    for i in range(len(hs)):
        q = float(fl.state("chute_deploy")["q_pa"][i])
        out.append({"q_pa": q, "q_psf": u.pa_to_psf(q), "altitude_m": float(fl.state("chute_deploy")["altitude_m"][i]),
                    "events_s": {k: float(fl.t_s(k)[i]) for k in ("armed", "separation", "chute_deploy")}})
    return out


def record(mission, design: Design, sense: str, history: History, adversary=None, source="", extra=None) -> WorstCase:
    """A WorstCase whose q is what the re-flight gives (so the file and a re-flight agree)."""
    adv = check_adversary(adversary or {}, "worst case", "adversary")
    r = refly(mission, design, [history], [adv])[0]
    return WorstCase(sense, r["q_pa"], r["altitude_m"], one_lane_spec(history), adv, source, r["events_s"], extra or {})


def parse_worst_case(d, where, sense) -> tuple[History, dict, dict]:
    name = f"worst_case.{sense}"
    if not isinstance(d, dict):
        raise InputError(where, name, short_repr(d), "expected an object")
    for k in ("q_pa", "altitude_m"):
        v = d.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(where, f"{name}.{k}", v, "not a finite number")
    h = history_from_spec(d.get("history"), where, f"{name}.history")
    adv = check_adversary(d.get("adversary", {}), where, f"{name}.adversary")
    return h, adv, d


def predicted_block(mission, wc_max: WorstCase, wc_min: WorstCase, q_d_psf: float, source: str,
                    wc_hmin: WorstCase | None = None) -> dict:
    """The design file's ``predicted``: the worst case the histories give and whether it meets the
    criteria. ``wc_hmin``: the lowest-deployment history (certified designs): the altitude
    criterion is judged on the lowest of the three (``h_deploy_min_*``)."""
    c = mission.criteria
    # q on each q-extremal history; the altitude on the lowest of all the histories (it bounds the others)
    h_low = min(w.altitude_m for w in (wc_max, wc_min, wc_hmin) if w is not None)
    ok_max = criteria_check(mission, wc_max.q_pa, h_low, 0.0, True, True)
    ok_min = criteria_check(mission, wc_min.q_pa, h_low, 0.0, True, True)
    qx, qn = wc_max.q_psf, wc_min.q_psf
    extra = {}
    if wc_hmin is not None:
        extra = {"h_deploy_min_ft": u.m_to_ft(h_low), "h_deploy_min_m": h_low,
                 "h_deploy_min_source": wc_hmin.source if h_low == wc_hmin.altitude_m else
                 ("q_max worst case" if h_low == wc_max.altitude_m else "q_min worst case")}
    return {"source": source,
            "q_max_psf": qx, "q_max_pa": wc_max.q_pa, "q_min_psf": qn, "q_min_pa": wc_min.q_pa,
            "h_deploy_q_max_ft": u.m_to_ft(wc_max.altitude_m), "h_deploy_q_max_m": wc_max.altitude_m,
            "h_deploy_q_min_ft": u.m_to_ft(wc_min.altitude_m), "h_deploy_q_min_m": wc_min.altitude_m,
            "G": (qx - q_d_psf) ** 2 + (qn - q_d_psf) ** 2,
            "q_window_psf": [u.pa_to_psf(c.q_deploy_min_pa), u.pa_to_psf(c.q_deploy_max_pa)],
            **extra,
            "all_pass": bool(ok_max["q_at_deployment"]["pass"] and ok_min["q_at_deployment"]["pass"]
                             and ok_max["deployment_altitude"]["pass"])}


def _verify_q(where, sense: str, r: dict, recorded: dict, pred: dict, tol_psf: float) -> dict:
    """One q-extremal history re-flown (``r``) against what the file records for it and predicts."""
    if not math.isfinite(r["q_pa"]):
        raise InputError(where, f"worst_case.{sense}", None, "the history never deploys the chute when re-flown")
    rec = float(recorded["q_pa"])
    said = float(pred[f"q_{sense}_pa"])
    d_rec = u.pa_to_psf(r["q_pa"]) - u.pa_to_psf(rec)
    d_pred = u.pa_to_psf(r["q_pa"]) - u.pa_to_psf(said)
    if abs(d_rec) > tol_psf:
        raise InputError(where, f"worst_case.{sense}.q_pa", rec,
                         f"re-flown history gives {r['q_psf']:.2f} psf, the file says {u.pa_to_psf(rec):.2f} psf "
                         f"(tolerance {tol_psf} psf)")
    if abs(d_pred) > tol_psf:
        raise InputError(where, f"predicted.q_{sense}_pa", said,
                         f"the worst-case history re-flown gives {r['q_psf']:.2f} psf, the prediction says "
                         f"{u.pa_to_psf(said):.2f} psf (tolerance {tol_psf} psf): edited or forged prediction")
    h_said = float(pred[f"h_deploy_q_{sense}_m"])
    if abs(r["altitude_m"] - h_said) > 1.0:
        raise InputError(where, f"predicted.h_deploy_q_{sense}_m", h_said,
                         f"the worst-case history re-flown deploys at {r['altitude_m']:.1f} m: edited or forged prediction")
    return {"recorded_psf": u.pa_to_psf(rec), "reflown_psf": r["q_psf"], "diff_psf": d_pred, "altitude_m": r["altitude_m"]}


def _verify_hmin(where, r: dict, recorded: dict) -> dict:
    """The lowest-deployment history re-flown (``r``) against the altitude the file records for it
    (within 1 m; the prediction of the lowest deployment is checked on all histories together)."""
    if not math.isfinite(r["altitude_m"]):
        raise InputError(where, "worst_case.hmin", None, "the history never deploys the chute when re-flown")
    rec = float(recorded["altitude_m"])
    if abs(r["altitude_m"] - rec) > 1.0:
        raise InputError(where, "worst_case.hmin.altitude_m", rec,
                         f"re-flown history deploys at {r['altitude_m']:.1f} m, the file says {rec:.1f} m")
    return {"altitude_m": r["altitude_m"], "recorded_altitude_m": rec, "reflown_psf": r["q_psf"]}


def verify_design(mission, doc: dict, where="design file", tol_psf=REFLY_TOL_PSF) -> dict:
    """Re-fly the design file's worst-case histories; refuse (InputError) unless they reproduce its
    ``predicted`` q range within ``tol_psf`` and its ``all_pass`` is what the criteria say.

    Returns {sense: {recorded_psf, reflown_psf, diff_psf}, all_pass}."""
    wcs = doc.get("worst_case")
    if not isinstance(wcs, dict):
        raise InputError(where, "worst_case", None,
                         "missing: the design file carries no worst-case histories to verify (re-run the optimiser)")
    design = Design.of(doc)
    senses = SENSES + (("hmin",) if "hmin" in wcs else ())
    parsed = {s: parse_worst_case(wcs.get(s), where, s) for s in senses}
    flown = refly(mission, design, [parsed[s][0] for s in senses], [parsed[s][1] for s in senses])
    pred = doc["predicted"]
    out = {s: (_verify_hmin(where, r, parsed[s][2]) if s == "hmin" else
               _verify_q(where, s, r, parsed[s][2], pred, tol_psf)) for s, r in zip(senses, flown)}
    wc_objs = {s: WorstCase(s, f["q_pa"], f["altitude_m"], {}) for s, f in zip(senses, flown)}
    blk = predicted_block(mission, wc_objs["max"], wc_objs["min"], 0.0, "", wc_objs.get("hmin"))
    if "hmin" in wc_objs:
        said = pred.get("h_deploy_min_m")
        if isinstance(said, bool) or not isinstance(said, (int, float)) or not math.isfinite(said):
            raise InputError(where, "predicted.h_deploy_min_m", said,
                             "missing or not a number (the file carries worst_case.hmin)")
        if abs(blk["h_deploy_min_m"] - said) > 1.0:
            raise InputError(where, "predicted.h_deploy_min_m", said,
                             f"the worst-case histories re-flown deploy no lower than {blk['h_deploy_min_m']:.1f} m: "
                             "edited or forged prediction")
        out["h_deploy_min_m"] = blk["h_deploy_min_m"]
    truth = blk["all_pass"]
    if "all_pass" in pred and pred["all_pass"] is not truth:
        raise InputError(where, "predicted.all_pass", pred["all_pass"],
                         f"the re-flown worst case {'meets' if truth else 'violates'} the criteria: edited or forged")
    out["all_pass"] = truth
    return out
