"""Link test fixtures: a linked pair of pseudo-terminals (a "null-modem cable" between two device paths)."""

from __future__ import annotations

import pytest
from linkhelpers import PtyCable


@pytest.fixture
def pty_cable():
    cable = PtyCable()
    yield cable
    cable.close()
