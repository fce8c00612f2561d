"""The config field rules (``mbpge.config``)."""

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
    num = isinstance(x, int | float) and not isinstance(x, bool) and abs(x) < float("inf")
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
