"""MixWeights: validation errors, band resolution, complementary ramps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lineup.errors import BandError, LineupInputError
from lineup.spectral.weights import MixWeights


def test_defaults_are_the_papers_bands() -> None:
    w = MixWeights()
    c, s = w.content(6146), w.style(6146)
    assert c.k == 100 and c.tail == 0.0 and np.all(c.head == 1.0)
    assert s.k == 3000 and s.tail == 0.0
    assert np.all(s.head[:100] == 0.0) and np.all(s.head[100:] == 1.0)


@pytest.mark.parametrize(
    "spec, fragment",
    [
        ({"style_band": (200, 100)}, "empty"),
        ({"content_band": (-1, 10)}, "below mode 0"),
        ({"ramp": -2}, "ramp"),
        ({"style_gain": float("nan")}, "finite"),
        ({"content_weights": []}, "empty"),
        ({"style_weights": [1.0, float("inf")]}, "finite"),
        ({"bogus": 1}, "bogus"),
        # issue 9: accepted by the API, then failing in the worker
        ({"style_gain": 1e300}, "style_gain"),
        ({"content_gain": 101}, "content_gain"),
        ({"style_weights": [1.0, -1e3]}, "[-100, 100]"),
        ({"style_band": (0, 10**9)}, "past mode"),
    ],
)
def test_invalid_specs_raise_band_error(spec: dict, fragment: str) -> None:
    with pytest.raises(BandError) as ei:
        MixWeights(**spec)
    assert isinstance(ei.value, LineupInputError)
    assert ei.value.code == "invalid-band"
    assert fragment in str(ei.value)


def test_band_outside_spectrum() -> None:
    with pytest.raises(BandError, match=r"outside the spectrum \[0, 50\)"):
        MixWeights(style_band=(60, None)).style(50)
    # an upper end past the top is clipped (the paper's 3000 on a coarse mesh) ...
    s = MixWeights(style_band=(10, 3000)).style(50)
    assert s.k == 10 and s.tail == 1.0
    # ... unless strict
    with pytest.raises(BandError, match="beyond the spectrum"):
        MixWeights(style_band=(10, 3000), strict=True).style(50)
    with pytest.raises(BandError, match="explicit"):
        MixWeights(content_weights=[1.0] * 60).content(50)


def test_parse() -> None:
    assert MixWeights.parse(None) == MixWeights()
    w = MixWeights(ramp=4)
    assert MixWeights.parse(w) is w
    assert MixWeights.parse({"ramp": 4}) == w
    with pytest.raises(BandError):
        MixWeights.parse([1, 2])  # type: ignore[arg-type]


def test_top_band_is_a_tail_not_a_head() -> None:
    """[100, top) needs 100 eigenvectors (complement), not all of them."""
    s = MixWeights(style_band=(100, None), style_gain=1.5).style(6146)
    assert s.k == 100 and s.tail == 1.5
    assert np.all(s.head == 0.0)
    np.testing.assert_array_equal(s.full()[100:], 1.5)
    c = MixWeights(content_band=(0, None)).content(6146)
    assert c.k == 0 and c.tail == 1.0  # W_c = I costs nothing


def test_explicit_weights_and_gain() -> None:
    w = MixWeights(content_weights=[1.0, 0.5, 0.25], content_gain=2.0).content(10)
    np.testing.assert_allclose(w.full(), [2, 1, 0.5] + [0] * 7)


@settings(max_examples=60, deadline=None)
@given(
    cut=st.integers(1, 400),
    ramp=st.floats(0.0, 80.0),
    n=st.integers(500, 3000),
)
def test_complementary_bands_sum_to_one(cut: int, ramp: float, n: int) -> None:
    w = MixWeights(content_band=(0, cut), style_band=(cut, None), ramp=ramp)
    total = w.content(n).full() + w.style(n).full()
    np.testing.assert_allclose(total, 1.0, atol=1e-15)
    c = w.content(n).full()
    assert np.all(np.diff(c) <= 1e-15)  # monotone roll-off
    assert np.all((c >= 0) & (c <= 1))
    if ramp == 0:
        np.testing.assert_array_equal(c, (np.arange(n) < cut).astype(float))
    else:
        # fully inside well below the edge, fully out well above
        assert np.all(c[: max(0, int(cut - ramp / 2) - 1)] == 1.0)
        assert np.all(c[int(np.ceil(cut + ramp / 2)) :] == 0.0)


def test_ramped_band_both_edges() -> None:
    s = MixWeights(style_band=(100, 3000), ramp=20).style(6146)
    assert s.k == 3010
    full = s.full()
    assert full[89] == 0.0 and full[110] == 1.0 and 0 < full[100] < 1
    assert full[2989] == 1.0 and full[3010] == 0.0 and 0 < full[2999] < 1


def test_model_validate_paths_raise_band_error() -> None:
    """The service and workers validate with model_validate: same error type and code."""
    with pytest.raises(BandError, match="ramp"):
        MixWeights.model_validate({"ramp": -1})
    with pytest.raises(BandError, match="empty"):
        MixWeights.model_validate_json('{"style_band": [5, 2]}')
    with pytest.raises(BandError):
        MixWeights.model_validate([1, 2])
    w = MixWeights.model_validate({"style_band": [100, None]})
    assert w.style_band == (100, None)
    assert MixWeights.model_validate(w.model_dump(mode="json")) == w


@pytest.mark.parametrize(("value", "word"), [(float("nan"), "NaN"), (float("inf"), "Infinity"),
                                             (float("-inf"), "-Infinity")])
def test_explicit_weights_that_are_not_numbers_are_named_as_sent(value: float, word: str
                                                                 ) -> None:
    """JSON's NaN / Infinity literals parse to floats: refused naming the field, the
    index and the literal (the API's 422 says the same), from a dict and from JSON."""
    for field in ("content_weights", "style_weights"):
        with pytest.raises(BandError, match=f"{field}: weight 2 is {word}: explicit weights "
                           "must be finite"):
            MixWeights.parse({field: [1.0, 0.5, value]})
    with pytest.raises(BandError, match="weight 0 is NaN"):
        MixWeights.model_validate_json('{"style_weights": [NaN]}')
