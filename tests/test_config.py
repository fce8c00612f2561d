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
