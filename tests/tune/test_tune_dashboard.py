"""optuna-dashboard reads the tuning journal that ``perdpp tune`` writes (optional extra ``dashboard``)."""

from __future__ import annotations

import io
import json
from pathlib import Path
from wsgiref.util import setup_testing_defaults

import pytest

from tune_helpers import run_cli, tune_cmd

dashboard = pytest.importorskip("optuna_dashboard")


def test_dashboard_lists_the_study_and_its_trials(storage: Path) -> None:
    proc = run_cli(tune_cmd(storage, "dash", "--trials", "3", "--maps", "map1", "--epochs", "2", "--seeds", "0"))
    assert proc.returncode == 0, proc.stderr
    from optuna_dashboard._storage_url import get_storage  # what the optuna-dashboard command does with a path

    app = dashboard.wsgi(get_storage(str(storage)))
    status: list[str] = []

    def get(path: str) -> dict:
        environ: dict = {"PATH_INFO": path, "REQUEST_METHOD": "GET", "wsgi.input": io.BytesIO()}
        setup_testing_defaults(environ)
        body = b"".join(app(environ, lambda s, h, exc=None: status.append(s)))
        assert status[-1].startswith("200"), status[-1]
        return json.loads(body)

    studies = get("/api/studies")["study_summaries"]
    (study,) = [s for s in studies if s["study_name"] == "dash"]
    detail = get(f"/api/studies/{study['study_id']}")
    assert len(detail["trials"]) == 3
