"""Roller grips (`LeaderRegion.constrain`) on both engines, and rigid
rotations of the leaders.

A roller grip "x" prescribes u_x only: on the FEM side u_y is a free DOF
(traction-free in y), on the PBD side the rule computes it as at a follower.
"""

import math

import numpy as np
import pytest

from pbd_vs_fem.case import Case, FEMSettings, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.casefile import case_from_dict, case_to_dict
from pbd_vs_fem.fem import linear as lin
from pbd_vs_fem.fem import solve_case
from pbd_vs_fem.geometry import Box, Rectangle
from pbd_vs_fem.pbd import FOLLOWER, build_model, equilibrium, run

L, H, D = 10.0, 4.0, 0.5


def uniaxial(rule=Rule(), nu=0.3, lattice=Lattice("square")) -> Case:
    """Rollers in x at both ends, the top-left corner pinned in both
    components: the exact solution of isotropic elasticity is uniaxial
    stress, u_x = eps x, u_y = -nu eps (y - H)."""
    return Case(
        name="roller_test", description="uniaxial stress between roller grips", shape=Rectangle(L, H),
        lattice=lattice, rule=rule, steps=10,
        leaders=(
            LeaderRegion("pin", Box(xmax=0.0, ymin=H), Program()),
            LeaderRegion("left", Box(xmax=0.0), Program(), constrain="x"),
            LeaderRegion("right", Box(xmin=L), Program(velocity=(D / 10, 0.0), ramp_steps=10), constrain="x"),
        ),
        fem=FEMSettings(nu=nu, h=1.5),
    )


def test_constrain_is_validated_and_round_trips():
    with pytest.raises(ValueError, match="constrain 'z'.*xy, x, y"):
        LeaderRegion("g", Box(), constrain="z")
    case = uniaxial()
    d = case_to_dict(case)
    assert "constrain" not in d["leaders"][0] and d["leaders"][1]["constrain"] == "x"
    back = case_from_dict(d)
    assert [r.constrain for r in back.leaders] == ["xy", "x", "x"]
    d["leaders"][1]["constrain"] = "xz"
    with pytest.raises(ValueError, match=r"leaders\[1\]\.constrain.*'xy' \| 'x' \| 'y'"):
        case_from_dict(d)


@pytest.mark.parametrize("order", [1, 2])
def test_fem_roller_patch_test_is_uniaxial_stress_exactly(order):
    case = uniaxial(nu=0.3)
    sol = solve_case(case.with_fem(order=order))
    loc = sol.basis.doflocs
    eps = D / L
    exact = np.empty(sol.n_dofs)
    exact[0::2] = eps * loc[0, 0::2]
    exact[1::2] = -0.3 * eps * (loc[1, 1::2] - H)
    assert np.abs(sol.u - exact).max() < 1e-10 * D
    # u_y is constrained only at the pin: one DOF
    fixed_y = sol.fixed_dofs[sol.fixed_dofs % 2 == 1]
    assert len(fixed_y) == 1
    # the rollers carry no y reaction, nor does the pin (uniaxial stress)
    r = sol.reactions
    assert abs(r["right"][1]) < 1e-12 and abs(r["left"][1]) < 1e-12 and abs(r["pin"][1]) < 1e-12
    assert r["right"][0] > 0 and r["left"][0] + r["pin"][0] == pytest.approx(-r["right"][0], rel=1e-10)


def test_fem_clamp_differs_from_roller():
    clamp = uniaxial()
    clamp = Case(**{**clamp.__dict__, "leaders": tuple(
        LeaderRegion(r.name, r.region, r.program, r.release_step, "xy") for r in clamp.leaders)})
    a, b = solve_case(clamp), solve_case(uniaxial())
    assert np.abs(a.u - b.u).max() > 1e-3 * D


def test_pbd_roller_leaves_uy_to_the_rule():
    # barycentre: u_y is decoupled and has no source, so it is exactly 0 at
    # every site, roller leaders included; u_x is exactly linear
    m = build_model(uniaxial())
    x = equilibrium(m)
    u = x - m.reference
    body = np.arange(m.n_body)
    assert np.abs(u[body, 0] - D / L * m.reference[body, 0]).max() < 1e-12
    assert np.abs(u[:, 1]).max() < 1e-12
    # Poisson rule: the roller leaders' u_y is the rule's, not 0
    mp = build_model(uniaxial(rule=Rule("poisson", K=0.05)))
    up = equilibrium(mp) - mp.reference
    lead = np.flatnonzero(mp.leader_region[: mp.n_body] >= 1)
    assert np.abs(up[lead, 1]).max() > 1e-3 * D
    assert np.abs(up[lead, 0] - D / L * mp.reference[lead, 0]).max() < 1e-12  # x stays prescribed
    # and the exact equilibrium is the Jacobi step's fixed point
    traj = run(mp, steps=6000, every=None, tol=1e-13, progress=False)
    assert np.abs(traj.positions[-1] - (mp.reference + up)).max() < 1e-9


def corner_case(angle, nu=0.3) -> Case:
    """Four corner leaders moved by the rotation of the rectangle about its
    centre by `angle` (radians): finite if `finite`, else its linearisation."""
    corners = [(0.0, 0.0), (L, 0.0), (0.0, H), (L, H)]
    regs = []
    for (cx, cy) in corners:
        box = Box(xmin=cx if cx > 0 else -math.inf, xmax=cx if cx == 0 else math.inf,
                  ymin=cy if cy > 0 else -math.inf, ymax=cy if cy == 0 else math.inf)
        regs.append(LeaderRegion(f"c{cx:g},{cy:g}", box, Program()))
    return Case(name="rotation_test", description="corners rotated", shape=Rectangle(L, H), steps=1,
                leaders=tuple(regs), fem=FEMSettings(nu=nu, h=1.0))


def rotation_displacements(angle, finite):
    c = np.array([L / 2, H / 2])
    p = np.array([(0.0, 0.0), (L, 0.0), (0.0, H), (L, H)]) - c
    if finite:
        R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
        return p @ R.T - p
    return angle * np.stack([-p[:, 1], p[:, 0]], axis=1)


def _fem_strain(sol):
    return np.abs(lin.strain(sol.space, sol.u)).max()


def test_fem_small_rotation_gives_no_strain_and_finite_rotation_strain_is_second_order():
    case = corner_case(0.0)
    small = solve_case(case, leader_displacements=rotation_displacements(1e-3, finite=False))
    assert _fem_strain(small) < 1e-12
    # linear elasticity is objective only to first order: a finite rotation
    # strains it, by (1 - cos angle) times a field independent of the angle
    s30 = _fem_strain(solve_case(case, leader_displacements=rotation_displacements(math.pi / 6, True)))
    s60 = _fem_strain(solve_case(case, leader_displacements=rotation_displacements(math.pi / 3, True)))
    assert s30 > 1e-3
    assert s60 / (1 - math.cos(math.pi / 3)) == pytest.approx(s30 / (1 - math.cos(math.pi / 6)), rel=1e-8)


def pbd_bond_strain(model, x):
    """Largest engineering strain of a follower's bonds, | |x_k - x_j| / |x0_k - x0_j| - 1 |."""
    nbh = model.neighbours
    d = x[nbh.indices] - x[nbh.rows]
    e = np.hypot(d[:, 0], d[:, 1]) / nbh.length - 1.0
    fol = model.kind[nbh.rows] == FOLLOWER
    return float(np.abs(e[fol]).max())


def test_pbd_rotation_of_the_leaders_strains_the_barycentre_lattice():
    m = build_model(corner_case(0.0))
    small = [pbd_bond_strain(m, equilibrium(m, rotation_displacements(t, finite=False))) for t in (1e-4, 2e-4)]
    # first order in the angle: the componentwise rule is not objective
    assert small[0] > 0.05 * 1e-4
    assert small[1] / small[0] == pytest.approx(2.0, rel=1e-3)
    finite = pbd_bond_strain(m, equilibrium(m, rotation_displacements(math.pi / 6, finite=True)))
    assert finite > 0.05 * math.pi / 6 * 0.5
