"""The config field rules (``mbpge.config``)."""

import sys

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from mbpge.config import non_negative, positive, unit_interval


@given(
    st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(),
        st.booleans(),
        st.text(max_size=5),
        st.none(),
    )
)
@example(float("inf"))
@example(float("nan"))
@example(10**400)
def test_the_number_rules_accept_exactly_the_finite_numbers_in_range(x):
    # an int past float's range is no number either: settings are used as floats (the fifth
    # QA pass: --set model.noise_var=<401 digits> was an OverflowError deep in the model)
    num = isinstance(x, int | float) and not isinstance(x, bool) and abs(x) <= sys.float_info.max
    assert positive(x) == (num and x > 0)
    assert non_negative(x) == (num and x >= 0)
    assert unit_interval(x) == (num and 0 <= x <= 1)


def test_flat_and_nested_are_inverse_and_keep_an_empty_section():
    """The one pair of dotted-key helpers (launch, tune and confirm each had their own)."""
    from mbpge.config import deep_update, flat, nested

    tree = {"lr": 1e-3, "ppo": {"lr": 2e-4, "hidden": [64, 64]}, "dynamics": {}}
    dotted = {"lr": 1e-3, "ppo.lr": 2e-4, "ppo.hidden": [64, 64], "dynamics": {}}
    assert flat(tree) == dotted and nested(dotted) == tree
    # merged key by key, not replaced: ppo.hidden survives an override of ppo.lr
    assert deep_update(tree, {"ppo": {"lr": 1.0}})["ppo"] == {"lr": 1.0, "hidden": [64, 64]}


def test_real_array_reads_every_real_tensor_and_refuses_what_holds_no_numbers():
    """The fifth QA pass: a bfloat16 tensor was refused with torch's own text, a meta tensor
    was a raw NotImplementedError; an array's repr spanned two lines of the message."""
    import torch

    from mbpge.config import real_array

    x = torch.tensor([[0.5, -1.0]])
    for t in (x.bfloat16(), x.half(), x.double(), x.clone().requires_grad_()):
        np.testing.assert_array_equal(real_array(t, "x"), [[0.5, -1.0]])  # exact in each
    assert real_array(x.int(), "x").tolist() == [[0, -1]]
    assert real_array(x > 0, "x").tolist() == [[True, False]]
    for bad in (torch.empty(2, 3, device="meta"), np.zeros((40, 40), complex), None, "1.0"):
        with pytest.raises(TypeError, match="x must be a torch tensor, a NumPy array or") as e:
            real_array(bad, "x")
        assert "\n" not in str(e.value)


def test_a_refused_value_is_shown_on_one_short_line():
    """The sixth QA pass: a refused 401-digit number was printed whole (about 470 characters);
    layer sizes past 2^31-1 were refused as not 'positive integers'."""
    from mbpge.config import ConfigError, layer_sizes, positive, require

    with pytest.raises(ConfigError, match=r"^x = 100000000000\.\.\. \(401 digits\) is invalid"):
        require(10**400, positive, "x")
    assert not layer_sizes([2**31]) and layer_sizes([2**31 - 1])
    assert "2**31 - 1" in layer_sizes.allowed
