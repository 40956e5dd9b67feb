"""The landmark fit on the same derived heads sampled otherwise (issue 12: robust to the sampling).

Two heads of ``tests/data`` are two of the sampling check's variants (``tools/make_fit_test_heads.py
sampling``): female_old decimated coarser (ratio 0.18) and asian_male finer (0.5) than the heads
the fit was developed on, turned and moved otherwise. Each is fitted with the prior less both
keys of its ethnicity and gender (leave one out). The median holds, and asian_male_fine's worst too since the
mouth weights (its mouth corners were 6.08 mm); the worst error does not yet hold on female_old's
coarse ear lobe (sba / pa move with the sampling), which is issue 12's open part, so that check is
a strict expected failure (it fails the suite once the fit meets it).
"""

import numpy as np
import pytest

from headaging_addon.core.fit import fit_landmarks
from headaging_addon.core.fit.prior import load_prior

from .test_fit import errors_mm, load_head

#: head -> the prior's keys of its ethnicity and gender (left out: young and old)
RESAMPLED = {
    "female_old_coarse": ("$md-$ca-$fe-$yn", "$md-$ca-$fe-$ol"),
    "asian_male_fine": ("$md-$as-$ma-$yn", "$md-$as-$ma-$ol"),
}


@pytest.fixture(scope="module")
def resampled_errors():
    """name -> {landmark: error mm} of the leave-one-out fit (a few seconds per head)."""
    out = {}
    for name, keys in RESAMPLED.items():
        V, fv, fs, truth = load_head(name)
        out[name] = errors_mm(fit_landmarks(V, fv, fs, prior=load_prior().without(*keys)), truth)
    return out


@pytest.mark.parametrize("name", RESAMPLED)
def test_resampled_heads_landmark_median_error(resampled_errors, name):
    """Median <= 2 mm (measured female_old_coarse 0.75, asian_male_fine 0.95)."""
    assert np.median(list(resampled_errors[name].values())) <= 2.0


@pytest.mark.xfail(
    strict=True,
    reason="issue 12 open: the old ear lobe's error depends on the sampling "
    "(measured worst female_old_coarse 7.34 mm sba_r; asian_male_fine 4.40 mm tr)",
)
def test_resampled_heads_landmark_worst_error(resampled_errors):
    """Issue 12's worst <= 5 mm on the heads sampled otherwise."""
    assert max(max(err.values()) for err in resampled_errors.values()) <= 5.0


def test_resampled_heads_fail_only_where_the_sampling_moves_the_fit(resampled_errors):
    """Every landmark but those of the ears and the mouth corners within 5 mm: the open part of
    the issue is confined to them (measured worst elsewhere: female_old_coarse 4.53 g, asian_male_fine 4.40 tr)."""
    unstable = {"sba_l", "sba_r", "pa_l", "pa_r", "sa_l", "sa_r", "ch_l", "ch_r"}
    for err in resampled_errors.values():
        assert max(v for k, v in err.items() if k not in unstable) <= 5.0
