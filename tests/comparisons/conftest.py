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
    from pbd_vs_fem.comparisons.outputs import report as report_module
    from pbd_vs_fem.comparisons.outputs.report import report

    # in-process sweep (jobs=1): a pool's start-up costs more than the quick
    # sweep on a busy test worker (the pool has its own test; the command
    # line runs in test_report_quick)
    out = tmp_path_factory.mktemp("report") / "rep"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(report_module, "compare_case", _recording(report_module.compare_case))
        report(out, quick=True, jobs=1, progress=False)
    return out


#: The comparisons the quick report made (`compare_case(case)` with no
#: options), by case name: a later report of the same case in the same
#: test process may take them instead of computing them again.
QUICK_REPORT_COMPARISONS = {}


def _recording(compare_case):
    def recording(case, *args, **kwargs):
        comp = compare_case(case, *args, **kwargs)
        if not args and not kwargs:
            QUICK_REPORT_COMPARISONS[case.name] = comp
        return comp

    return recording


@pytest.fixture(name="reusing_quick_report_comparisons")
def _reusing_quick_report_comparisons():
    """The `reusing_quick_report_comparisons` wrapper."""
    return reusing_quick_report_comparisons


def reusing_quick_report_comparisons(compare_case):
    """`compare_case` that returns the quick report's comparison of an equal
    case called without options (deterministic: the same result), and
    computes anything else."""

    def reusing(case, *args, **kwargs):
        comp = QUICK_REPORT_COMPARISONS.get(case.name)
        if comp is not None and not args and not kwargs and comp.case == case:
            return comp
        return compare_case(case, *args, **kwargs)

    return reusing
