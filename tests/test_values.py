"""uavpath.values: the one finite-or-None and the one seed fold the library uses."""

import math

import numpy as np

from uavpath.experiments.spec import run_seeds
from uavpath.planners.common import make_rng
from uavpath.values import finite_or_none, seed_of


def test_finite_or_none_turns_what_json_cannot_hold_into_none():
    for v in (None, math.nan, math.inf, -math.inf, np.float32("nan"), np.inf):
        assert finite_or_none(v) is None
    got = finite_or_none(np.float32(1.5))
    assert got == 1.5 and type(got) is float
    assert finite_or_none(2) == 2.0 and finite_or_none(1.23456789, 4) == 1.2346
    assert finite_or_none(-0.0) == 0.0


def test_seed_of_is_the_fold_that_specs_and_planners_report():
    seq = np.random.SeedSequence(20210407)
    word = int(seq.generate_state(1, dtype=np.uint64)[0])
    assert seed_of(seq) == word >> 1 < 2**63
    kids = np.random.SeedSequence(5).spawn(3)
    assert run_seeds(5, 3) == [seed_of(k) for k in kids]
    gen, seed = make_rng(None)  # a drawn seed reproduces its run
    assert 0 <= seed < 2**63
    assert gen.random() == np.random.default_rng(seed).random()
