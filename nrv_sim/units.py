"""The one unit-conversion module.

SI is used everywhere inside the project (REP 103). The paper's English units
(ft, ft/s, lb, lbf, psf, slug/ft^3) appear only at the edges: configuration and
data files, reports and comparisons with the paper. Every conversion goes
through the constants and functions here. Exact definitions (NIST SP 811).
"""
from __future__ import annotations

import math

FT_M = 0.3048                      # 1 ft in m (exact)
IN_M = 0.0254                      # 1 in in m (exact)
LB_KG = 0.45359237                 # 1 lb (mass) in kg (exact)
G0_MPS2 = 9.80665                  # standard gravity (exact)
LBF_N = LB_KG * G0_MPS2            # 1 lbf in N
PSF_PA = LBF_N / FT_M**2           # 1 lbf/ft^2 in Pa (47.880259 Pa)
SLUG_KG = LBF_N / FT_M             # 1 slug in kg (14.593903 kg)
SLUG_FT3_KG_M3 = SLUG_KG / FT_M**3  # 1 slug/ft^3 in kg/m^3 (515.378818)
FT2_M2 = FT_M**2
DEG_RAD = math.pi / 180.0


def ft_to_m(x):
    return x * FT_M


def m_to_ft(x):
    return x / FT_M


def in_to_m(x):
    return x * IN_M


def ft2_to_m2(x):
    return x * FT2_M2


def m2_to_ft2(x):
    return x / FT2_M2


def fps_to_mps(x):
    return x * FT_M


def mps_to_fps(x):
    return x / FT_M


def lb_to_kg(x):
    return x * LB_KG


def kg_to_lb(x):
    return x / LB_KG


def psf_to_pa(x):
    return x * PSF_PA


def pa_to_psf(x):
    return x / PSF_PA


def deg_to_rad(x):
    return x * DEG_RAD


def rad_to_deg(x):
    return x / DEG_RAD


def per_m_to_per_ft(x):
    """Reynolds number per unit length: per m -> per ft."""
    return x * FT_M


def per_ft_to_per_m(x):
    return x / FT_M
