""":func:`write_recording`: a recording as files in DESIGN.md's formats (phone JSONL, UWB CSVs,
site, inter-anchor ranges, truth, meta).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from loggers.sim.recording import Recording

# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


TRUTH_HEADER = ("time_ns", "x", "y", "heading_rad", "activity")
TRUTH_STEPS_HEADER = ("t_start_ns", "t_end_ns", "length_m", "peak_to_valley", "a_max", "a_min")


def write_recording(rec: Recording, folder: str | Path) -> dict[str, Path]:
    """Write a recording in DESIGN.md's formats; returns {what: path}.

    phone.jsonl (Sensor Logger push messages, one per 0.25 s), uwb_fixes.csv, uwb_ranges.csv (when
    the scenario delivers them), site.json, anchor_ranges.csv, truth.csv
    (``time_ns,x,y,heading_rad,activity``), truth_steps.csv and meta.json (hidden parameters, and
    the fixes' degradations when set).
    """
    from tracker import formats

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    paths["phone"] = out / "phone.jsonl"
    formats.write_phone_jsonl(paths["phone"], rec.imu, rec.device_id, rec.session_id)
    if rec.scenario.uwb.fixes:
        paths["fixes"] = out / "uwb_fixes.csv"
        formats.write_uwb_fixes_csv(paths["fixes"], {rec.tag_id: rec.fixes})
    if rec.scenario.uwb.ranges:
        paths["ranges"] = out / "uwb_ranges.csv"
        formats.write_uwb_ranges_csv(paths["ranges"], {rec.tag_id: rec.ranges})
    paths["site"] = out / "site.json"
    formats.write_site(paths["site"], rec.site)
    paths["anchor_ranges"] = out / "anchor_ranges.csv"
    formats.write_anchor_ranges_csv(paths["anchor_ranges"], rec.anchor_ranges.rows())
    tr = rec.truth
    paths["truth"] = out / "truth.csv"
    with open(paths["truth"], "w", encoding="utf-8", newline="\n") as f:
        f.write(",".join(TRUTH_HEADER) + "\n")
        for row in zip(
            tr.t_ns.tolist(),
            tr.x.tolist(),
            tr.y.tolist(),
            tr.heading.tolist(),
            tr.activity.tolist(),
            strict=True,
        ):
            f.write(f"{row[0]},{row[1]!r},{row[2]!r},{row[3]!r},{row[4]}\n")
    st = tr.steps
    paths["truth_steps"] = out / "truth_steps.csv"
    with open(paths["truth_steps"], "w", encoding="utf-8", newline="\n") as f:
        f.write(",".join(TRUTH_STEPS_HEADER) + "\n")
        for i in range(len(st)):
            f.write(
                f"{int(st.t_start_ns[i])},{int(st.t_end_ns[i])},{float(st.length_m[i])!r},"
                f"{float(st.peak_to_valley[i])!r},{float(st.a_max[i])!r},{float(st.a_min[i])!r}\n"
            )
    paths["meta"] = out / "meta.json"
    meta = {
        "scenario": rec.scenario.name,
        "seed": rec.seed,
        "tag": rec.tag_id,
        "t_start_ns": rec.t_start_ns,
        "t_end_ns": rec.t_end_ns,
        "beta": rec.beta,
        "clock_offset_ns": rec.clock_offset_ns,
        "clock_drift_ppm": rec.scenario.uwb.clock_drift_ppm,
        "lever_arm_m": rec.scenario.uwb.lever_arm_m,
        "mount": rec.scenario.phone.mount if isinstance(rec.scenario.phone.mount, str) else "custom",
        "gravity_mode": rec.scenario.phone.gravity_mode,
        "step_count": rec.truth.step_count,
        "distance_m": rec.truth.distance_m,
        "reference": [list(p) for p in rec.scenario.reference],
        "hidden": {
            k: np.asarray(v).tolist()
            for k, v in rec.hidden.items()
            if k
            in (
                "acc_bias",
                "gyro_bias",
                "hard_iron_uT",
                "soft_iron",
                "earth_field_uT",
                "declination_rad",
                "mount_rotation",
            )
        },
    }
    u = rec.scenario.uwb
    if u.fix_sigma_m or u.fix_lag_s or u.fix_along_track_bias_m:  # written only when set
        meta["uwb_fixes"] = {
            "fix_sigma_m": u.fix_sigma_m,
            "fix_noise_corr_s": u.fix_noise_corr_s,
            "fix_lag_s": u.fix_lag_s,
            "fix_along_track_bias_m": u.fix_along_track_bias_m,
        }
    if "hand_grips" in rec.hidden:
        meta["hidden"]["hand_grips"] = {
            k: np.asarray(v).tolist() for k, v in rec.hidden["hand_grips"].items()
        }
    with open(paths["meta"], "w", encoding="utf-8") as f:
        json.dump(meta, f, indent=2)
        f.write("\n")
    return paths
