"""Estimates cached by model geometry and settings: re-estimating the same model slices nothing."""

from __future__ import annotations

import json

from acetadesk.printing.slicing.estimate import EstimateCache, estimate_model, model_digest

from .conftest import box


def test_the_cache_key_follows_geometry_and_settings(paper_profile, tmp_path):
    a, b = tmp_path / "a.stl", tmp_path / "b.stl"
    box(20, 20, 10).export(a)
    box(20, 20, 11).export(b)
    assert model_digest(a) == model_digest(a) and model_digest(a) != model_digest(b)
    cache = EstimateCache(tmp_path / "cache")
    k = cache.key(model_digest(a), paper_profile, overrides={}, orientation="auto")
    assert k == cache.key(model_digest(a), paper_profile, overrides={}, orientation="auto")
    assert k != cache.key(model_digest(a), paper_profile, overrides={"infill_sparse_density": 20})
    assert k != cache.key(model_digest(b), paper_profile, overrides={}, orientation="auto")
    assert cache.get(k) is None


def test_re_estimating_a_model_takes_the_cached_figures_without_slicing(engine, paper_profile, tmp_path):
    model = tmp_path / "cube.stl"
    box(20, 20, 10).export(model)
    cache = EstimateCache(tmp_path / "cache")
    first = estimate_model(model, paper_profile, cache=cache, top_k=1, keep_gcode=tmp_path / "1.gcode")
    assert (tmp_path / "1.gcode").is_file() and len(list(cache.folder.glob("*.json"))) == 1
    again = estimate_model(model, paper_profile, cache=cache, top_k=1, keep_gcode=tmp_path / "2.gcode")
    assert not (tmp_path / "2.gcode").exists()  # nothing was sliced
    assert json.dumps(again.to_json()) == json.dumps(first.to_json())  # as the CLI and the case keep it
    other = estimate_model(
        model,
        paper_profile,
        {"infill_sparse_density": 20},
        cache=cache,
        top_k=1,
        keep_gcode=tmp_path / "3.gcode",
    )
    assert (tmp_path / "3.gcode").is_file() and other.filament_mm < first.filament_mm
