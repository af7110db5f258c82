"""The plug-in registry scans the installed entry points once per process, and still finds them."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from rafnn_cli import controllers


def test_entry_points_are_scanned_once_and_plugins_found(monkeypatch: pytest.MonkeyPatch) -> None:
    scans = []

    def fake_entry_points(group: str) -> list[SimpleNamespace]:
        scans.append(group)
        return [SimpleNamespace(name="pid2", value="rafnn_cli.controllers.pid:PidController")]

    monkeypatch.setattr(controllers, "entry_points", fake_entry_points)
    controllers._entry_points.cache_clear()
    try:
        assert controllers.controller_class("pid2") is controllers.controller_class("pid")
        for name in ("rafnn", "nn", "pid", "pid2"):
            controllers.controller_class(name)
        assert set(controllers.available()) == {"rafnn", "nn", "pid", "pid2"}
        assert scans == ["rafnn.controllers"]
        monkeypatch.setitem(controllers.BUILTIN, "pid3", "rafnn_cli.controllers.pid:PidController")
        assert "pid3" in controllers.available()  # the built-in table is read live (tests add to it)
        assert scans == ["rafnn.controllers"]
    finally:
        controllers._entry_points.cache_clear()
