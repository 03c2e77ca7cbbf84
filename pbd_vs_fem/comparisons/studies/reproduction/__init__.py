"""Reproducing the paper's figures: its claims as data (`claims`), the
shape measures (`shapes`, `measures`), the readings of the paper
(`readings`), the runs (`runs`, `workers`), the verdicts (`verdicts`), the open
choices no reading varies, tried at one alternative (`variants`), the
ASTM pair search (`pair`) and `reproduce` (`runner`).

Every catalogue case states what the paper says its figure shows, as
`Claim` rows: the quoted sentence, the figure, the measures and the
condition on each that would reproduce it. A *reading* is a hypothesis
about the paper's tool: a set of case options applied to every case at
once, never a per-case knob. `reproduce` runs the catalogue under each
reading and evaluates every claim; `comparisons.outputs.reproduction_page`
writes what it found.
"""

from .claims import CLAIMS, NOT_ENCODED, OPS, WHY_NOT, QUICK_CASES, QUICK_REPORT_CASES, Claim, Cond, claim_steps, references, run_length
from .measures import MEASURES, M
from .pair import PAIR_STEPS, PAIR_VARIANTS, PairRow, astm_pair, pair_rows
from .readings import READINGS, apply_reading, effective_reading, parse_reading
from .runner import cpu_seconds, reproduce
from .runs import BEFORE_BREAK, Run, simulate, simulate_gauss_seidel
from .shapes import (SYMMETRIES, astm_asymmetry, attached_followers, attached_sites, axial_profile, closest_pair,
                     crack_duration, crack_front, crossed_columns, detached_sites, edge_departure, first_break,
                     first_break_in_gauge, follower_islands, front_bulge, hesitation, moving_regions, neck_ratio,
                     pe1_asymmetry, pe1_peak_place, pe2_near_leaders, peak_and_return, pieces, profile_distance,
                     reversals, thirds_spread, thirds_strain)
from .variants import VARIANTS, Variant, resized_square, swapped_shear_rows, variant_cases
from .verdicts import SENSITIVITY, VERDICTS, Reproduction, Verdict, evaluate, threshold_at, verdict_of, verdicts_for
