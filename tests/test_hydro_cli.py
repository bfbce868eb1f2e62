"""``driftnav hydro run`` end to end on the embedded Walnut Grove junction at a coarse mesh: the
.sww it prints (last line), its cache, its catalog record with lineage, and ingest reading it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from catalog import Catalog
from tasks.ingest.adapters import open_forecast
from tasks.ingest.rasterize import rasterize_layers
from tasks.ingest.region import RegionConfig, default_region_path, region_grid
from tests.test_cli import cli

ARGS = ("hydro", "run", "--date", "2026-06-03", "--mesh-m", "80", "--hours", "0.25", "--wind", "3@270")


def test_hydro_run_caches_registers_and_ingests(capfd, tmp_path):
    code, out, err = cli(capfd, *ARGS, "--out", str(tmp_path))
    assert code == 0, err
    lines = out.strip().splitlines()
    path = Path(lines[-1])
    assert path.suffix == ".sww" and path.is_file() and path.is_relative_to(tmp_path / "hydro" / "walnut_grove")
    assert "(ran)" in out and "wind 3@270" in out
    code, out2, err = cli(capfd, *ARGS, "--out", str(tmp_path))
    assert code == 0, err
    assert out2.strip().splitlines()[-1] == str(path) and "(cached)" in out2
    cat = Catalog(str(tmp_path / "catalog"))
    runs = cat.search(kind="hydro_run")
    assert len(runs) == 1 and runs["region"].iloc[0] == "walnut_grove"
    assert set(cat.lineage(runs["id"].iloc[0])["kind"]) == {"config", "layers"}
    # ingest reads it as one more model format, onto the region's grid
    cfg = RegionConfig.load(default_region_path())
    g = region_grid(cfg, 40.0)
    fc = open_forecast(path, grid=g)
    assert fc.attrs["source_format"] == "anuga"
    speed = np.hypot(fc["u"].values, fc["v"].values)
    water = rasterize_layers(cfg, g)[cfg.water_layer]
    assert np.isfinite(speed[:, water]).all()  # every water cell, banks included (even at 80 m triangles)
    assert np.isnan(speed[:, ~water]).any()  # land far from the mesh
    assert np.nanmax(speed) < 3.0
    # the day starts 2 h before local midnight (America/Los_Angeles, UTC-7 in June)
    assert str(fc["time"].values[0])[:16] == "2026-06-03T05:00"


def test_bad_flags_are_one_line_errors(capfd, tmp_path):
    code, out, err = cli(capfd, "hydro", "run", "--date", "2026-06-03", "--wind", "fast", "--out", str(tmp_path))
    assert code != 0 and "--wind must be SPEED@FROM_DEG" in err
    code, out, err = cli(capfd, "hydro", "run", "--date", "2026-06-03", "--mesh-m", "-5", "--workspace", str(tmp_path))
    assert code != 0 and "--mesh-m must be a positive number" in err
    assert not (tmp_path / "hydro").exists() or not list((tmp_path / "hydro").rglob("*.sww"))


def test_anuga_is_a_configurable_forecast_format(tmp_path):
    import yaml

    data = yaml.safe_load(default_region_path().read_text())
    data["forecast"]["format"] = "anuga"
    data["layers_path"] = str(default_region_path().parent / data["layers_path"])
    cfg = RegionConfig.from_dict(data)
    assert cfg.forecast.format == "anuga" and cfg.hydro.mesh_m == 20.0
    data["hydro"]["reaches"]["georgiana"]["bank_depth_m"] = 99.0
    with pytest.raises(ValueError, match="hydro.reaches.georgiana.bank_depth_m"):
        RegionConfig.from_dict(data)
