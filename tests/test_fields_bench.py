"""``heatfields bench fields`` record format (slow: it times 3k and 12k clouds)."""

from __future__ import annotations

import pytest


@pytest.mark.slow
def test_bench_fields_quick_records():
    from heatfields.bench import run_suite

    recs = run_suite("fields", quick=True)
    names = {r.name.split("[")[0] for r in recs}
    for stage in ("laplacian", "normals", "boundary", "keypoints", "factorisation", "surface_frames", "total"):
        assert f"preprocessing.{stage}" in names
    assert {"query_1pt_256walks", "query_100pt_256walks", "peel_loop_one_core"} <= names
    for r in recs:
        d = r.as_json()
        assert set(d) == {"suite", "name", "n_points", "value", "unit", "baseline", "ratio"}
        assert d["suite"] == "fields" and d["value"] >= 0
