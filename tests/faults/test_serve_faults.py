"""``zeroplay serve`` when a served run directory vanishes under it (deleted, unmounted): its
files are answered 404 in one line, the catalog goes on without its checkpoints."""

import shutil

import pytest

starlette = pytest.importorskip("starlette")
from starlette.testclient import TestClient  # noqa: E402

from selfplay.serve import Catalog, Server, create_app  # noqa: E402
from tests.selfplay import serve_fixtures  # noqa: E402


def test_a_run_directory_that_vanishes_is_one_line_404_and_the_catalog_goes_on(tmp_path):
    run = serve_fixtures.run_dir(tmp_path / "run")
    server = Server(Catalog([str(run)], [], max_simulations=1000), leaves_per_step=16)
    with TestClient(create_app(server)) as client:
        assert client.get("/api/runs/run0/metrics").status_code == 200
        assert [c["id"] for c in client.get("/api/catalog").json()["agents"]
                if c["id"].startswith("run0/")]
        shutil.rmtree(run)
        for route in ("/api/runs/run0/metrics", "/api/runs/run0/games"):
            response = client.get(route)
            assert response.status_code == 404, response.text
            error = response.json()["error"]
            assert "\n" not in error and "is gone" in error and str(run) in error
        catalog = client.get("/api/catalog")
        assert catalog.status_code == 200
        assert not [c for c in catalog.json()["agents"] if c["id"].startswith("run0/")]
