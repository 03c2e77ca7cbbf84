import pytest

from pbd_vs_fem.case import Case, FEMSettings, LeaderRegion, Lattice, Program, Rule
from pbd_vs_fem.geometry import Box, Rectangle


def strip_case(lattice="square", width=40.0, height=8.0, d=0.4, rule="barycentre", K=0.0, h=1.0):
    """A strip whose left edge is held and right edge pulled by d.

    The leader regions are the edge lines themselves, so the PBD leaders
    (the edge columns of sites) and the FEM Dirichlet boundary coincide.
    """
    return Case(
        name=f"strip_{lattice}",
        description="Clamped strip pulled at one end.",
        shape=Rectangle(width, height),
        lattice=Lattice(lattice),
        rule=Rule(rule, K=K),
        leaders=(
            LeaderRegion("held", Box(xmax=0.0)),
            LeaderRegion("pulled", Box(xmin=width), Program(velocity=(d, 0.0), ramp_steps=1)),
        ),
        steps=1,
        fem=FEMSettings(h=h),
    )


@pytest.fixture(name="strip_case")
def _strip_case_factory():
    """The `strip_case` factory."""
    return strip_case


@pytest.fixture(scope="session")
def quick_report(tmp_path_factory):
    """The quick report (`pbd-vs-fem report --quick`), built once per test process (the tests
    that read it share an xdist group, so once per run)."""
    from pbd_vs_fem.comparisons.report import report

    # in-process sweep (jobs=1): a pool's start-up costs more than the quick
    # sweep on a busy test worker (the pool has its own test; the command
    # line runs in test_report_quick)
    out = tmp_path_factory.mktemp("report") / "rep"
    report(out, quick=True, jobs=1, progress=False)
    return out
