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


@pytest.mark.slow
def test_bench_fields_online_records():
    import numpy as np

    from heatfields.bench.fields import _geodesic_records, _online_records
    from heatfields.experiments.timing import banana_points

    recs = _online_records("banana3k", banana_points(3000), quick=True) + _geodesic_records(quick=True)
    names = {r.name.split("[")[0] for r in recs}
    assert {"online.total_to_ready_scene", "online.scene_setup", "laplacian.fast_total", "laplacian.fast_idt_total",
            "factorisation.superlu",
            "scene_setup.far_field_grid", "scene_setup.anchors_rim_progress_gradient",
            "update.laplacian", "update.heat_policy", "geodesic_error.faces"} <= names
    by = {r.name: r for r in recs}
    # accuracy records are numbers, not timings: the faces scheme is within 10% of potpourri3d
    g = by["geodesic_error.faces[sphere_fibonacci4k]"]
    assert g.value < 1.1 * g.baseline
    assert by["laplacian.fast_vs_robust_eig16_max_rel_diff[sphere_fibonacci4k]"].value < 0.01
    # as operators: the same stiffness to 2% on the regular sphere (tests/test_fastlaplacian.py)
    assert by["laplacian.fast_vs_robust_stiffness_rel_diff[sphere_fibonacci4k]"].value < 0.02
    assert 0 < by["laplacian.fast_vs_robust_mass_rel_diff[sphere_fibonacci4k]"].value < 0.05
    # with the intrinsic flips the masses agree too (measured 0.4% at 3k-10k)
    assert by["laplacian.fast_idt_vs_robust_stiffness_rel_diff[sphere_fibonacci4k]"].value < 0.02
    assert 0 < by["laplacian.fast_idt_vs_robust_mass_rel_diff[sphere_fibonacci4k]"].value < 0.01
    assert all(np.isfinite(r.value) for r in recs)


@pytest.mark.slow
def test_bench_fields_query_records():
    import numpy as np

    from heatfields.bench.fields import _query_records
    from heatfields.experiments.timing import banana_points

    recs = _query_records("banana3k", banana_points(3000), quick=True, cached=True)
    by = {r.name.split("[")[0]: r for r in recs}
    assert {"query.compiled_1pt_256walks", "query.per_call_1pt_256walks", "query.batch_100pt_256walks",
            "cached.query_1pt", "cached.angle_error_p95", "cached.build"} <= set(by)
    assert by["query.compiled_1pt_256walks"].baseline is not None  # the per-call path of main, in process
    assert by["cached.answered_fraction"].value > 0.9  # the query points lie in the grid's band
    assert {"cached.lazy_build", "cached.lazy_path_mean", "cached.lazy_path_p99", "cached.lazy_path_nodes"} <= set(by)
    # the path stays in the band (3.5 spacings off, band 2-5 spacings): the grid answers it
    assert all(r.value > 0.95 for r in recs if r.name.startswith("cached.lazy_path_cached_fraction"))
    assert all(np.isfinite(r.value) for r in recs)


def test_surface_path_keeps_its_offset_and_step():
    import numpy as np

    from heatfields.bench.fields import surface_path
    from heatfields.geometry import shapes

    cloud = shapes.banana(3000)
    X = surface_path(cloud, 0.02, 2e-4, 200, seed=1)
    d, j = cloud.tree.query(X)
    # the offset along a sample's normal from a point of its tangent plane within a few spacings
    assert np.all(d <= np.hypot(0.02, 3 * cloud.h)) and np.median(d) > 0.019
    steps = np.linalg.norm(np.diff(X, axis=0), axis=1)
    assert np.median(steps) == pytest.approx(2e-4, rel=0.05)


@pytest.mark.slow
def test_bench_fields_walk_count_records():
    import numpy as np

    from heatfields.bench import timeit
    from heatfields.bench.fields import _walk_count_records, online_preprocessing_timings
    from heatfields.experiments.timing import banana_points

    _, field, scene = online_preprocessing_timings(banana_points(3000))
    c = field.cloud
    X = np.ascontiguousarray(c.points[:30] + 0.02 * c.normals[:30])
    def per_point(fn):
        return timeit(lambda: [fn(i) for i in range(30)], repeat=1) / 30

    cq = scene.compiled_query(256)
    recs = _walk_count_records("banana3k", scene, cq, X, True, per_point, per_point(lambda i: cq.query(X[i])))
    by = {r.name.split("[")[0]: r for r in recs}
    assert {f"query.compiled_1pt_{w}walks" for w in (128, 64, 32)} <= set(by)
    for w in (256, 128, 64, 32):
        med, p95 = by[f"query.angle_error_median_{w}walks"].value, by[f"query.angle_error_p95_{w}walks"].value
        assert 0 <= med <= p95 <= 180
    assert by["query.compiled_1pt_32walks"].baseline is not None
