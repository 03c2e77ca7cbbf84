"""What the calibration table shows, computed from its rows.

Every sentence here is built from the numbers of the table it describes:
which rules give ν_fit ≈ 0, which reach a positive ν, how far the residual
error stays from zero, and where x and y differ.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

#: |ν_fit| below this counts as "ν_fit ≈ 0".
NU_ZERO = 0.05
#: |Δν| above this counts as anisotropic.
ANISO = 0.05


def _ok(rows):
    return [r for r in rows if r.get("status") == "ok" and math.isfinite(r.get("nu_fit", math.nan))]


def _rule_label(r) -> str:
    return f"poisson K = {r['K']:g}" if r["rule"] == "poisson" else r["rule"]


def _config_label(r) -> str:
    return f"{r['lattice']}/{r['neighbourhood']}/{_rule_label(r)}"


def patterns(rows) -> list[str]:
    """Sentences describing the table (tension rows unless said otherwise)."""
    rows = list(rows)
    ok = _ok(rows)
    out = []
    failed = [r for r in rows if r.get("status") != "ok"]
    if failed:
        cfgs = sorted({_config_label(r) for r in failed})
        out.append(f"{len(failed)} of {len(rows)} rows failed ({len(cfgs)} configurations, e.g. "
                   f"{', '.join(cfgs[:3])}): {failed[0]['status']}")
    tension = [r for r in ok if r["load"] in ("tension_x", "tension_y")]
    if not tension:
        return out + ["no tension row succeeded: nothing to summarise"]
    by_rule = defaultdict(list)
    for r in tension:
        by_rule[_rule_label(r)].append(r)
    order = sorted(by_rule, key=lambda k: (k.startswith("poisson"), k))
    for rule in order:
        rs = by_rule[rule]
        nus = np.array([r["nu_fit"] for r in rs])
        errs = np.array([r["error_rms_at_fit"] for r in rs])
        zero = int(np.sum(np.abs(nus) < NU_ZERO))
        pos = int(np.sum(nus > NU_ZERO))
        out.append(
            f"{rule}: ν_fit from {nus.min():.3f} to {nus.max():.3f} (median {np.median(nus):.3f}) over {len(rs)} tension rows; "
            f"{zero} within ±{NU_ZERO:g} of 0, {pos} above +{NU_ZERO:g}; error left at ν_fit from "
            f"{errs.min():.2e} to {errs.max():.2e} (median {np.median(errs):.2e})"
        )
    zero_rules = [k for k in order if np.all(np.abs([r["nu_fit"] for r in by_rule[k]]) < NU_ZERO)]
    pos_rules = [k for k in order if np.any(np.array([r["nu_fit"] for r in by_rule[k]]) > NU_ZERO)]
    out.append("rules with ν_fit ≈ 0 in every tension row: " + (", ".join(zero_rules) if zero_rules else "none"))
    out.append("rules that reach a positive ν_fit in some tension row: " + (", ".join(pos_rules) if pos_rules else "none"))
    for nb in ("cn", "cn-1", "2nd-shell"):
        rs = [r for r in tension if r["neighbourhood"] == nb and r["rule"] == "barycentre"]
        if rs:
            errs = np.array([r["error_rms_at_fit"] for r in rs])
            worst_nb = max(rs, key=lambda r: r["error_rms_at_fit"])
            out.append(
                f"barycentre, neighbourhood {nb}: error left at ν_fit from {errs.min():.2e} to {errs.max():.2e} "
                f"(largest: {worst_nb['lattice']}, {worst_nb['load']})"
            )
    pois = [r for r in tension if r["rule"] == "poisson"]
    if pois:
        px = np.array([r["nu_fit"] for r in pois if r["load"] == "tension_x"])
        py = np.array([r["nu_fit"] for r in pois if r["load"] == "tension_y"])
        if len(px) and len(py):
            out.append(
                f"poisson rule: median ν_fit {np.median(px):.3f} under tension along x against {np.median(py):.3f} "
                f"along y (max {px.max():.3f} against {py.max():.3f}): the rule couples the x displacement into y only"
            )
        ks = sorted({r["K"] for r in pois})
        med = [np.median([r["nu_gauge_pbd"] for r in pois if r["K"] == k and r["load"] == "tension_x"
                          and r["neighbourhood"] == "cn" and math.isfinite(r["nu_gauge_pbd"])] or [math.nan]) for k in ks]
        med = np.array(med)
        ratio = med / np.array(ks)
        tail = ""
        if len(ks) > 1 and np.all(np.isfinite(ratio)):
            rel = float(np.ptp(ratio) / abs(ratio.mean())) if ratio.mean() else math.inf
            tail = (f"; ν_gauge / K = {ratio.mean():.3g} within {100 * rel:.2g} %: proportional to K" if rel < 0.05
                    else f"; ν_gauge / K from {ratio.min():.3g} to {ratio.max():.3g}")
        top = max(r["nu_fit"] for r in pois)
        sat = sum(1 for r in pois if r["nu_fit"] > 0.98)
        out.append("poisson rule, k = CN, tension x: median ν_gauge " + ", ".join(
            f"{m:.3g} at K = {k:g}" for k, m in zip(ks, med)) + tail +
            (f"; {sat} rows put ν_fit at the upper end of the search (> 0.98, max {top:.3f}): the best isotropic "
             "fit sits at the end of the admissible range" if sat else ""))
    best = min(tension, key=lambda r: r["error_rms_at_fit"])
    worst = max(tension, key=lambda r: r["error_rms_at_fit"])
    out.append(
        f"smallest error left at ν_fit: {best['error_rms_at_fit']:.2e} ({_config_label(best)}, {best['load']}, "
        f"ν_fit = {best['nu_fit']:.3f}); largest: {worst['error_rms_at_fit']:.2e} ({_config_label(worst)}, {worst['load']})"
    )
    pairs = {}
    for r in ok:
        if math.isfinite(r.get("anisotropy_nu", math.nan)):
            pairs[_config_label(r)] = (r["anisotropy_nu"], r.get("anisotropy_energy", math.nan))
    if pairs:
        aniso = {k: v for k, v in pairs.items() if abs(v[0]) > ANISO}
        top = sorted(pairs.items(), key=lambda kv: -abs(kv[1][0]))[:3]
        out.append(
            f"x against y: {len(aniso)} of {len(pairs)} configurations differ by more than {ANISO:g} in ν_fit; largest "
            + "; ".join(f"{k} (Δν = {v[0]:+.3f}, E_x/E_y − 1 = {v[1]:+.3f})" for k, v in top)
        )
    shear = [r for r in ok if r["load"] == "shear"]
    if shear:
        en = np.array([r["energy_scale"] for r in shear])
        tens = {(_config_label(r)): r["energy_scale"] for r in ok if r["load"] == "tension_x"}
        ratio = [r["energy_scale"] / tens[_config_label(r)] for r in shear
                 if _config_label(r) in tens and tens[_config_label(r)]]
        if ratio:
            ratio = np.array(ratio)
            out.append(
                f"shear: energy scale from {en.min():.3g} to {en.max():.3g}; against tension x it is "
                f"{ratio.min():.3g} to {ratio.max():.3g} times (1 for one consistent isotropic stiffness)"
            )
    return out


def patterns_markdown(rows) -> str:
    return "".join(f"- {s}\n" for s in patterns(rows))


def patterns_text(rows) -> str:
    return "\n".join(f"  {s}" for s in patterns(rows))
