"""The plug-in passes rafnn's controller contract, run from its own tests."""

from __future__ import annotations

import pytest

from rafnn_cli.testing import CONTRACT


@pytest.mark.parametrize("check", CONTRACT, ids=lambda check: check.__name__)
def test_the_rafnn_contract(check) -> None:
    check("pd")
