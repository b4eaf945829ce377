"""The sites (paper-like outdoor field, warehouse with racks) and the scenario factories of
:data:`SCENARIOS`, each drawing its person, phone and day from its seed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from loggers.sim.params import (
    EarthField,
    Leg,
    PhoneParams,
    Scenario,
    Stop,
    Turn,
    UwbParams,
    Walk,
    WalkerParams,
    _as_rows,
)
from tracker.types import (
    Anchor,
    Rack,
    Site,
)

# --------------------------------------------------------------------------------------------
# Sites and scenarios
# --------------------------------------------------------------------------------------------


def paper_site() -> Site:
    """The paper-like outdoor site: 6 anchors on the perimeter of a 30 m × 26 m area (anchor 1 at the
    origin, anchor 2 on +x, anchor 5 opposite anchor 2, anchor 3 and 6 at opposite corners)."""
    anchors = (
        Anchor("1", 0.0, 0.0, 2.2),
        Anchor("2", 15.0, 0.0, 2.0),
        Anchor("3", 30.0, 0.0, 2.4),
        Anchor("4", 30.0, 26.0, 2.1),
        Anchor("5", 15.0, 26.0, 2.3),
        Anchor("6", 0.0, 26.0, 2.0),
    )
    return Site(anchors=anchors, tag_height_m=1.0, name="paper-outdoor")


def warehouse_site() -> Site:
    """A 40 m × 25 m warehouse: four rows of steel racks (split by a cross aisle at x = 19..21),
    aisles 3.8 m wide, racks 2.5 m high, 8 anchors on the perimeter at 5–5.5 m."""
    anchors = (
        Anchor("1", 0.0, 0.0, 5.2),
        Anchor("2", 20.0, 0.0, 5.5),
        Anchor("3", 40.0, 0.0, 5.0),
        Anchor("4", 40.0, 12.5, 5.4),
        Anchor("5", 40.0, 25.0, 5.1),
        Anchor("6", 20.0, 25.0, 5.5),
        Anchor("7", 0.0, 25.0, 5.3),
        Anchor("8", 0.0, 12.5, 5.0),
    )
    racks = tuple(
        Rack(x0, y0, x1, y0 + 1.2, 2.5)
        for y0 in (4.0, 9.0, 14.0, 19.0)
        for x0, x1 in ((6.0, 19.0), (21.0, 34.0))
    )
    return Site(anchors=anchors, racks=racks, tag_height_m=1.0, name="warehouse")


#: Ranges the scenario seed draws a person from: β, step length per speed (s), the peak-to-valley
#: D (m/s²) at the reference speed (m/s), pelvis yaw sway (deg).
PERSON_BETA = (0.40, 0.55)
PERSON_STEP_PER_SPEED_S = (0.17, 0.23)
PERSON_D_AT_REF = (3.5, 5.5)
PERSON_REF_SPEED = 1.2
PERSON_SWAY_YAW_DEG = (3.0, 6.0)


def _people(seed: int, mount: str) -> tuple[WalkerParams, PhoneParams, UwbParams, EarthField]:
    """The person, phone and day a scenario seed picks (all inside realistic ranges)."""
    rng = np.random.default_rng([int(seed) & (2**63 - 1), 7])
    beta = float(rng.uniform(*PERSON_BETA))
    per_speed = float(rng.uniform(*PERSON_STEP_PER_SPEED_S))
    # the step law follows the body: at the reference speed, D lands in a realistic band
    d_ref = float(rng.uniform(*PERSON_D_AT_REF))
    base = beta * d_ref**0.25 - per_speed * PERSON_REF_SPEED
    walker = WalkerParams(
        beta=beta,
        step_length_base_m=base,
        step_length_per_speed_s=per_speed,
        sway_yaw_deg=float(rng.uniform(*PERSON_SWAY_YAW_DEG)),
    )
    sign = np.where(rng.random(3) < 0.5, -1.0, 1.0)
    soft = np.eye(3) + np.triu(rng.normal(0.0, 0.03, (3, 3)))
    soft = 0.5 * (soft + soft.T)
    phone = PhoneParams(
        acc_bias=tuple(float(v) for v in rng.normal(0.0, 0.08, 3)),  # type: ignore[arg-type]
        gyro_bias=tuple(float(v) for v in sign * rng.uniform(0.005, 0.02, 3)),  # type: ignore[arg-type]
        hard_iron_uT=tuple(float(v) for v in rng.normal(0.0, 10.0, 3)),  # type: ignore[arg-type]
        soft_iron=_as_rows(soft),
        mount=mount,
        mount_tilt_deg=(float(rng.normal(0.0, 3.0)), float(rng.normal(0.0, 3.0))),
    )
    uwb = UwbParams(clock_offset_ns=int(rng.choice([-1, 1]) * rng.uniform(20e6, 80e6)))
    earth = EarthField(declination_deg=float(rng.uniform(-180.0, 180.0)))
    return walker, phone, uwb, earth


def _scenario(
    name: str,
    site: Site,
    plan: tuple[Leg, ...],
    start_xy: tuple[float, float],
    start_heading_deg: float,
    reference: tuple[tuple[float, float], ...],
    seed: int,
    mount: str,
) -> Scenario:
    """A scenario of ``plan`` on ``site`` walked by the person, phone and day ``seed`` picks
    (:func:`_people`). start_xy: m, GF.  start_heading_deg: degrees CCW from +x.  reference: (K, 2)
    m, GF, the reference path the paper scores against."""
    walker, phone, uwb, earth = _people(seed, mount)
    return Scenario(
        name,
        site,
        plan,
        start_xy=start_xy,
        start_heading_deg=start_heading_deg,
        walker=walker,
        phone=phone,
        uwb=uwb,
        earth=earth,
        reference=reference,
    )


def paper_line(seed: int = 0, mount: str = "paper_zup") -> Scenario:
    """Paper experiment 1: 15 s still near anchor 2, walk 25 m toward anchor 5 (speeding up), turn
    back, 10 s still, walk back (slowing down), 5 s still. 50 m in all; reference line anchor 2 → 5."""
    plan: tuple[Leg, ...] = (
        Stop(15.0),
        Walk(15.0, 12.0, 1.0, 1.1),
        Walk(15.0, 25.5, 1.4),
        Turn(180.0),
        Stop(10.0),
        Walk(15.0, 13.0, 1.3, 1.2),
        Walk(15.0, 0.5, 0.9),
        Stop(5.0),
    )
    reference = ((15.0, 0.0), (15.0, 26.0))
    return _scenario("paper_line", paper_site(), plan, (15.0, 0.5), 90.0, reference, seed, mount)


def paper_loop(seed: int = 0, mount: str = "paper_zup") -> Scenario:
    """Paper experiment 2: 10 s still near anchor 6, a ~93 m loop to the opposite corner (anchor 3)
    and back by another way, pace changing, walking turns; 5 s still at the end."""
    plan: tuple[Leg, ...] = (
        Stop(10.0),
        Walk(5.0, 6.0, 1.2),
        Walk(28.5, 1.5, 1.5),
        Walk(28.5, 20.0, 1.1, 1.3),
        Walk(14.0, 14.0, 1.0),
        Walk(1.5, 24.5, 1.4, 1.0),
        Stop(5.0),
    )
    reference = ((1.5, 24.5), (5.0, 6.0), (28.5, 1.5), (28.5, 20.0), (14.0, 14.0), (1.5, 24.5))
    return _scenario("paper_loop", paper_site(), plan, (1.5, 24.5), -60.0, reference, seed, mount)


def warehouse_aisles(seed: int = 0, mount: str = "belt_upright") -> Scenario:
    """Aisles between steel racks: a serpentine through three aisles with picking stops, turns in
    place to face a rack, rack NLOS on ranges and magnetic disturbance near racks."""
    plan: tuple[Leg, ...] = (
        Stop(8.0),
        Walk(3.0, 7.1, 1.1),
        Walk(15.0, 7.1, 1.3),
        Stop(4.0),
        Turn(90.0),
        Stop(5.0),
        Turn(-90.0),
        Walk(37.0, 7.1, 1.4),
        Walk(37.0, 12.1, 1.2),
        Walk(20.0, 12.1, 1.2, 0.9),
        Stop(6.0),
        Turn(-120.0),
        Stop(3.0),
        Walk(20.0, 17.1, 1.0),
        Walk(30.0, 17.1, 1.2),
        Stop(4.0),
        Turn(-90.0),
        Stop(4.0),
        Walk(3.0, 17.1, 1.4, 1.2),
        Walk(3.0, 2.0, 1.1),
        Stop(5.0),
    )
    reference = ((2.0, 2.0), *((leg.x, leg.y) for leg in plan if isinstance(leg, Walk)))
    return _scenario("warehouse_aisles", warehouse_site(), plan, (2.0, 2.0), 90.0, reference, seed, mount)


#: UWB of the sparse hand-held scenario: fixes at this rate (Hz) with this noise (m, std per axis),
#: the real-phone protocol's hardest setting (issue 9).
SPARSE_FIX_HZ = 1.0
SPARSE_FIX_SIGMA_M = 1.0
#: Master latency of the lagging-fixes scenario (s): within the 0.1–0.3 s of real masters.
LAGGING_FIX_LAG_S = 0.2


def handheld_loop(seed: int = 0, mount: str = "handheld") -> Scenario:
    """paper_loop walked with the phone held in front to be read (mount ``handheld``: grip offset and
    pitch, re-grips, sway, shake, the arm's damping), UWB fixes at 10 Hz as in paper_loop."""
    return replace(paper_loop(seed, mount), name="handheld_loop")


def handheld_sparse(seed: int = 0, mount: str = "handheld") -> Scenario:
    """handheld_loop with sparse, noisy fixes: SPARSE_FIX_HZ with SPARSE_FIX_SIGMA_M white noise per
    axis on top of the master's own error (the real-phone protocol's 1 Hz / 1 m setting)."""
    sc = replace(paper_loop(seed, mount), name="handheld_sparse")
    return sc.with_uwb(rate_hz=SPARSE_FIX_HZ, fix_sigma_m=SPARSE_FIX_SIGMA_M)


def lagging_fixes(seed: int = 0, mount: str = "paper_zup") -> Scenario:
    """paper_loop (same person, phone and mount) with fixes that lag: the master stamps each fix
    LAGGING_FIX_LAG_S after the ranges it was solved from."""
    sc = replace(paper_loop(seed, mount), name="lagging_fixes")
    return sc.with_uwb(fix_lag_s=LAGGING_FIX_LAG_S)


#: UWB of the correlated-fixes scenario: this much extra noise (m, std per axis), correlated over
#: this long (s): a master that smooths its solutions, multipath that moves with the walker.
CORRELATED_FIX_SIGMA_M = 0.3
CORRELATED_FIX_CORR_S = 0.5


def correlated_fixes(seed: int = 0, mount: str = "paper_zup") -> Scenario:
    """paper_loop (same person, phone and mount) whose fixes carry CORRELATED_FIX_SIGMA_M of noise
    correlated over CORRELATED_FIX_CORR_S: consecutive 10 Hz fixes err alike, so their difference
    understates the noise."""
    sc = replace(paper_loop(seed, mount), name="correlated_fixes")
    return sc.with_uwb(fix_sigma_m=CORRELATED_FIX_SIGMA_M, fix_noise_corr_s=CORRELATED_FIX_CORR_S)


#: Scenario factories by name: ``SCENARIOS[name](seed) -> Scenario``.
SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "paper_line": paper_line,
    "paper_loop": paper_loop,
    "warehouse_aisles": warehouse_aisles,
    "handheld_loop": handheld_loop,
    "handheld_sparse": handheld_sparse,
    "lagging_fixes": lagging_fixes,
    "correlated_fixes": correlated_fixes,
}
