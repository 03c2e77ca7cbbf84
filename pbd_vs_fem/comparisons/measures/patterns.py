"""What the calibration table shows, computed from its rows.

Every sentence here is built from the numbers of the table it describes:
which rules give ν_fit ≈ 0, which reach a positive ν, how far the residual
error stays from zero, and where x and y differ.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from ... import rule_kinds
from ...pbd import rules

#: |ν_fit| below this counts as "ν_fit ≈ 0".
NU_ZERO = 0.05
#: |Δν| above this counts as anisotropic.
ANISO = 0.05


def _ok(rows):
    return [r for r in rows if r.get("status") == "ok" and math.isfinite(r.get("nu_fit", math.nan))]


def _finite_strain(r) -> bool:
    """The row's rule is the elastic rule on a finite-strain energy (its `model` column)."""
    energy = rule_kinds.ELASTIC_MODELS.get(r.get("model") or "")
    return energy is not None and energy.finite_strain


def _rule_label(r) -> str:
    if _finite_strain(r):
        return f"{r['rule']} ({r['model']})"
    return f"poisson K = {r['K']:g}" if r["rule"] == "poisson" else r["rule"]


def _config_label(r) -> str:
    return f"{r['lattice']}/{r['neighbourhood']}/{_rule_label(r)}"


def patterns(rows) -> list[str]:
    """Sentences describing the table (tension rows unless said otherwise),
    then `material_patterns`."""
    rows = list(rows)
    ok = _ok(rows)
    out = _failures(rows)
    tension = [r for r in ok if r["load"] in ("tension_x", "tension_y")]
    if not tension:
        return out + ["no tension row succeeded: nothing to summarise"]
    out += _rule_ranges(tension)
    out += _neighbourhood_errors(tension)
    out += _poisson_tension(tension)
    out += _extremes(tension)
    out += _anisotropy(ok)
    out += _shear(ok)
    return out + material_patterns(rows)


def _failures(rows) -> list[str]:
    """How many rows failed, in how many configurations, and why the first."""
    failed = [r for r in rows if r.get("status") != "ok"]
    if not failed:
        return []
    cfgs = sorted({_config_label(r) for r in failed})
    return [f"{len(failed)} of {len(rows)} rows failed ({len(cfgs)} configurations, e.g. "
            f"{', '.join(cfgs[:3])}): {failed[0]['status']}"]


def _rule_ranges(tension) -> list[str]:
    """Per rule: the range of ν_fit and of the error left there; then the
    rules at ν_fit ≈ 0 everywhere and those that reach a positive ν_fit."""
    by_rule = defaultdict(list)
    for r in tension:
        by_rule[_rule_label(r)].append(r)
    order = sorted(by_rule, key=lambda k: (k.startswith("poisson"), k))
    out = []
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
    out.append("rules with ν_fit ≈ 0 in every tension row: " + (", ".join(zero_rules) if zero_rules else "none")
               + " (clamped grips: they prescribe u_y = 0, which a componentwise rule then holds everywhere)")
    out.append("rules that reach a positive ν_fit in some tension row: " + (", ".join(pos_rules) if pos_rules else "none"))
    return out


def _neighbourhood_errors(tension) -> list[str]:
    """The barycentre rule's error left at ν_fit per neighbourhood."""
    out = []
    for nb in ("cn", "cn-1", "2nd-shell"):
        rs = [r for r in tension if r["neighbourhood"] == nb and r["rule"] == "barycentre"]
        if rs:
            errs = np.array([r["error_rms_at_fit"] for r in rs])
            worst_nb = max(rs, key=lambda r: r["error_rms_at_fit"])
            out.append(
                f"barycentre, neighbourhood {nb}: error left at ν_fit from {errs.min():.2e} to {errs.max():.2e} "
                f"(largest: {worst_nb['lattice']}, {worst_nb['load']})"
            )
    return out


def _poisson_tension(tension) -> list[str]:
    """The Poisson rule under tension: x against y, and ν_gauge against K."""
    pois = [r for r in tension if r["rule"] == "poisson"]
    if not pois:
        return []
    out = []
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
    return out


def _extremes(tension) -> list[str]:
    """The smallest and the largest error left at ν_fit."""
    best = min(tension, key=lambda r: r["error_rms_at_fit"])
    worst = max(tension, key=lambda r: r["error_rms_at_fit"])
    return [
        f"smallest error left at ν_fit: {best['error_rms_at_fit']:.2e} ({_config_label(best)}, {best['load']}, "
        f"ν_fit = {best['nu_fit']:.3f}); largest: {worst['error_rms_at_fit']:.2e} ({_config_label(worst)}, {worst['load']})"
    ]


def _anisotropy(ok) -> list[str]:
    """How many configurations differ between x and y, and the largest."""
    pairs = {}
    for r in ok:
        if math.isfinite(r.get("anisotropy_nu", math.nan)):
            pairs[_config_label(r)] = (r["anisotropy_nu"], r.get("anisotropy_energy", math.nan))
    if not pairs:
        return []
    aniso = {k: v for k, v in pairs.items() if abs(v[0]) > ANISO}
    top = sorted(pairs.items(), key=lambda kv: -abs(kv[1][0]))[:3]
    return [
        f"x against y: {len(aniso)} of {len(pairs)} configurations differ by more than {ANISO:g} in ν_fit; largest "
        + "; ".join(f"{k} (Δν = {v[0]:+.3f}, E_x/E_y − 1 = {v[1]:+.3f})" for k, v in top)
    ]


def _shear(ok) -> list[str]:
    """The shear rows' energy scale, alone and against tension x."""
    shear = [r for r in ok if r["load"] == "shear"]
    if not shear:
        return []
    en = np.array([r["energy_scale"] for r in shear])
    tens = {(_config_label(r)): r["energy_scale"] for r in ok if r["load"] == "tension_x"}
    ratio = [r["energy_scale"] / tens[_config_label(r)] for r in shear
             if _config_label(r) in tens and tens[_config_label(r)]]
    if not ratio:
        return []
    ratio = np.array(ratio)
    return [
        f"shear: energy scale from {en.min():.3g} to {en.max():.3g}; against tension x it is "
        f"{ratio.min():.3g} to {ratio.max():.3g} times (1 for one consistent isotropic stiffness)"
    ]


def _finite(rs, key):
    return [r for r in rs if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]


def material_patterns(rows) -> list[str]:
    """Sentences on what the rule is as a material, from the rebuilt columns:
    the bulk operator, roller-grip ν, resolution and size dependence of the
    Poisson rule, identifiability, the error split, PE1 against the operator."""
    rows = list(rows)
    cfg = {}
    for r in rows:
        cfg.setdefault(_config_label(r), r)
    cfgs = list(cfg.values())  # one row per configuration
    return (_bulk_operator(cfgs) + _reciprocity(cfgs) + _roller_grips(cfgs) + _rigid_rotation(cfgs)
            + _resolution(cfgs) + _poisson_roller(cfgs) + _fit_status(rows) + _error_split(rows)
            + _pseudo_energy(cfgs))


def _bulk_operator(cfgs) -> list[str]:
    """The barycentre rule's distance to a Navier operator and its ν_bulk."""
    bulk = _finite([r for r in cfgs if r["rule"] == "barycentre"], "elastic_distance")
    if not bulk:
        return []
    zero = sorted({f"{r['lattice']}/{r['neighbourhood']}" for r in bulk if r["elastic_distance"] < 1e-9})
    pos = sorted(bulk, key=lambda r: -r["elastic_distance"])
    out = [
        f"bulk operator (stencil second moments, an interior site): the barycentre rule is exactly a Navier "
        f"operator (elastic distance < 1e-9) on {', '.join(zero) or 'no configuration'}; elsewhere the distance "
        f"to the nearest elastic operator reaches {pos[0]['elastic_distance']:.3g} ({pos[0]['lattice']}/"
        f"{pos[0]['neighbourhood']})"
    ]
    nus = np.array([r["nu_bulk"] for r in _finite(bulk, "nu_bulk")])
    if len(nus):
        out.append(
            f"isotropic part of the fitted C: 2D ratio ν_bulk from {nus.min():.3f} to {nus.max():.3f} over "
            f"{len(nus)} barycentre configurations (−1: λ = −μ, zero bulk modulus, no plane-strain value)"
        )
    return out


def _reciprocity(cfgs) -> list[str]:
    """How many Poisson configurations are flagged not reciprocal."""
    pois = [r for r in cfgs if r["rule"] == "poisson"]
    if not pois:
        return []
    flagged = [r for r in pois if "not reciprocal" in str(r.get("bulk_flags", ""))]
    return [f"poisson rule: {len(flagged)} of {len(pois)} configurations flagged not reciprocal (D_xy ≠ D_yx: "
            "no symmetric elasticity tensor) and not invariant under a rigid translation"]


def _roller_grips(cfgs) -> list[str]:
    """The barycentre rule under roller grips (along x, y, turned lattices),
    and the configurations whose roller columns are flagged."""
    out = []
    roll = _finite([r for r in cfgs if r["rule"] == "barycentre"], "nu_roller")
    if roll:
        z0 = sum(1 for r in roll if abs(r["nu_roller"]) < 1e-9)
        r90 = _finite(roll, "nu_roller_90")
        z90 = sum(1 for r in r90 if abs(r["nu_roller_90"]) < 1e-9)
        both = sum(1 for r in _finite(roll, "nu_bulk") if abs(r["nu_roller"]) < 1e-9 and abs(r["nu_bulk"] + 1) < 1e-9)
        out.append(
            f"roller-grip tension (u_y free at the grips): ν_roller = 0 (|ν| < 1e-9) in {z0} of {len(roll)} barycentre "
            f"configurations along x and {z90} of {len(r90)} along y; {both} of them have the bulk ν_bulk = −1: the "
            "frame's free edge (zero normal derivative per component) is not a traction-free edge"
        )
    ang = [r for r in cfgs if r["rule"] == "barycentre"]
    for key, deg in (("nu_roller_30", 30), ("nu_roller_45", 45)):
        got = _finite(ang, key)
        if got:
            z = sum(1 for r in got if abs(r[key]) < 1e-9)
            out.append(f"roller-grip tension at {deg}° to the lattice (the lattice turned): ν_roller = 0 in {z} of "
                       f"{len(got)} barycentre configurations with an equilibrium (componentwise: u_x and u_y decouple "
                       "at every orientation)")
    flagged_roll = [r for r in cfgs if str(r.get("roller_status", "ok")) not in ("ok", "")]
    if flagged_roll:
        out.append(f"roller or rotation columns flagged in roller_status: {len(flagged_roll)} of {len(cfgs)} "
                   "configurations (rules without an exact equilibrium; k = CN − 1 neighbourhoods whose fixed-point "
                   "system is singular, or whose gauge strain along the pull is negligible)")
    return out


def _rigid_rotation(cfgs) -> list[str]:
    """The bond strain a rigid rotation of four corner leaders leaves: the
    stiffness rule (it balances forces, not votes) stated apart."""
    rot_all = _finite(cfgs, "rotation_strain_small")
    finite = [r for r in _finite(cfgs, "rotation_strain_30") if _finite_strain(r)]
    stiff = [r for r in rot_all if rules.lookup(r["rule"]).weights == "stiffness" and not _finite_strain(r)]
    rot = [r for r in rot_all if rules.lookup(r["rule"]).weights != "stiffness"]
    out = []
    if finite:
        out.append(f"rigid rotation of four corner leaders by 30° under the elastic rule on the neo-Hookean energy "
                   f"(frame-indifferent): largest bond stretch {max(r['rotation_strain_30'] for r in finite):.1e} over "
                   f"{len(finite)} configurations")
    if stiff:
        out.append(f"rigid rotation of four corner leaders under the elastic rule (linear elasticity on the lattice's "
                   f"triangles): its body turns rigidly, largest linearised bond strain "
                   f"{max(r['rotation_strain_small'] for r in stiff):.1e} per radian over {len(stiff)} configurations")
    if rot:
        v = np.array([r["rotation_strain_small"] for r in rot])
        fem = np.array([r["rotation_strain_small_fem"] for r in _finite(rot, "rotation_strain_small_fem")])
        f30 = np.array([r["rotation_strain_30"] for r in _finite(rot, "rotation_strain_30")])
        s = (f"rigid rotation of four corner leaders: the PBD body's largest linearised bond strain is "
             f"{v.min():.3g} to {v.max():.3g} per radian of a small rotation over {len(v)} configurations")
        if len(fem):
            s += f" (linear FEM: at most {fem.max():.1e} per radian)"
        if len(f30):
            s += f"; at 30° the bond stretch reaches {f30.min():.3g} to {f30.max():.3g}"
            f30f = _finite(rot, "rotation_strain_30_fem")
            if f30f:
                s += f" (linear FEM {f30f[0]['rotation_strain_30_fem']:.3g}: objective to first order only)"
        out.append(s + ": no componentwise rule is objective")
    return out


def _resolution(cfgs) -> list[str]:
    """How far ν_fit of clamped tension x moves from a to a/2."""
    ref = [r for r in _finite(_finite(cfgs, "nu_fit_half"), "nu_fit") if r.get("nu_fit_half_status") == "ok"
           and r.get("fit_status") == "ok"]
    if not ref:
        return []
    dv = np.array([abs(r["nu_fit_half"] - r["nu_fit"]) for r in ref])
    return [f"ν_fit of clamped tension x from a to a/2: moves by at most {dv.max():.3g} (median {np.median(dv):.2g}) "
            f"over the {len(ref)} configurations fitted 'ok' at both spacings"]


def _poisson_roller(cfgs) -> list[str]:
    """The Poisson rule's roller ν at a/2, on a larger specimen, and with K
    scaled as a²: its resolution and size dependence."""
    pr = _finite([r for r in cfgs if r["rule"] == "poisson"], "nu_roller")
    if not pr:
        return []

    def ratio(key):
        return np.array([r[key] / r["nu_roller"] for r in _finite(pr, key) if abs(r["nu_roller"]) > 1e-9])

    half, size, resc = ratio("nu_roller_half"), ratio("nu_roller_2L"), ratio("nu_roller_half_K_a2")
    nr = np.array([r["nu_roller"] for r in pr])
    s = f"poisson rule under roller grips: ν_roller from {nr.min():.3g} to {nr.max():.3g}"
    if len(half):
        s += f"; at a/2 and the same K it is {np.median(half):.2f} times larger (median)"
    if len(size):
        s += f", on a specimen twice as large {np.median(size):.2f} times"
    if len(resc):
        s += (f"; with K scaled as a² (K/4 at a/2) it is {np.median(resc):.2f} times the value at a "
              f"(range {resc.min():.2f} to {resc.max():.2f})")
        if np.all(np.abs(resc - 1) < 0.1):
            s += ": K ∝ a² removes the resolution dependence (to within 10 %), not the size dependence"
    return [s]


def _fit_status(rows) -> list[str]:
    """The count of each ν_fit status, and the shear rows at the bound."""
    loads = [r for r in rows if r.get("status") == "ok" and r.get("fit_status")]
    if not loads:
        return []
    counts = defaultdict(int)
    for r in loads:
        counts[r["fit_status"]] += 1
    shear = [r for r in loads if r["load"] == "shear"]
    sb = sum(1 for r in shear if r["fit_status"] == "at bound")
    return ["fit status of ν_fit: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items()))
            + (f"; {sb} of {len(shear)} shear rows at the search bound" if shear else "")]


def _error_split(rows) -> list[str]:
    """The lattice and model-form parts of the error, and which dominates."""
    split = _finite(_finite([r for r in rows if r.get("status") == "ok"], "error_rms_lattice"), "error_rms_model")
    if not split:
        return []
    lat = np.array([r["error_rms_lattice"] for r in split])
    mod = np.array([r["error_rms_model"] for r in split])
    return [f"error split over {len(split)} rows: lattice error (PBD against its continuum limit) median "
            f"{np.median(lat):.2e}, model-form error (that limit against elasticity at ν_fit) median "
            f"{np.median(mod):.2e}; model form dominates in {int(np.sum(mod > lat))} rows"]


def _pseudo_energy(cfgs) -> list[str]:
    """PE1's stiffness under affine strain against the rule's operator."""
    pe = _finite([r for r in cfgs if r["rule"] == "barycentre"], "pseudo_energy_C11")
    pe = [r for r in pe if r["pseudo_energy_C11"] > 0 and math.isfinite(r.get("C11", math.nan))]
    if not pe:
        return []
    ratios = np.array([r["pseudo_energy_C12"] / r["pseudo_energy_C11"] for r in pe])
    return [f"pseudo-energy stiffness (PE1 under affine strain): C12/C11 from {ratios.min():.3g} to "
            f"{ratios.max():.3g}, against −1 for the rule's operator on the elastic lattices: PE1 is not the "
            "rule's energy"]


def patterns_markdown(rows) -> str:
    return "".join(f"- {s}\n" for s in patterns(rows))


def patterns_text(rows) -> str:
    return "\n".join(f"  {s}" for s in patterns(rows))
