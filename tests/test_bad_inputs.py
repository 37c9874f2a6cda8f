"""The bad-input sweep of ``tests/bad_inputs.py``: every case clear or handled, one test
per case (the id names the area and the case)."""

from __future__ import annotations

import pytest

from tests.bad_inputs import Case, sweep

CASES = sweep()

#: Known defects (case id: reason), run as strict xfails so that a fix shows; none now.
KNOWN_DEFECTS: dict[str, str] = {}


def _param(case: Case) -> object:
    reason = KNOWN_DEFECTS.get(case.id)
    if reason is None:
        return case
    return pytest.param(case, marks=pytest.mark.xfail(strict=True, reason=reason))


@pytest.mark.parametrize("case", [_param(c) for c in CASES], ids=[c.id for c in CASES])
def test_a_bad_input_gets_a_clear_error_and_changes_nothing(case: Case) -> None:
    outcome = case.run()
    assert outcome.verdict in ("clear", "handled"), f"{outcome.verdict}: {outcome.detail}"


def test_the_sweep_covers_every_area() -> None:
    areas = {c.area for c in CASES}
    assert {"filter", "bank", "mekf", "data", "predictors", "cli", "files"} <= areas
    assert len(CASES) >= 190
    assert len({c.id for c in CASES}) == len(CASES)  # every case has its own name
