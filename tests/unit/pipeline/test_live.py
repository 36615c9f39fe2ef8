def test_a_clients_points_are_checked_naming_the_field() -> None:
    rig, stereo, _state, _ref, mf = _setup(0.0)
    good = mf[0].to_dict()
    del good["revolution"], good["azimuth_index"]
    fp = parse_points(good, revolution=7, azimuth_index=3, where="frames[0]")
    assert (fp.revolution, fp.azimuth_index, fp.n_points) == (7, 3, mf[0].n_points)
    n = mf[0].n_points
    bad = [
        (
            {**good, "cov_mm2": good["cov_mm2"][:-1]},
            f"frames[0]: points.cov_mm2: has shape {n - 1} x 3 x 3, not {n} x 3 x 3",
        ),
        (
            {**good, "uv_left": [[float("nan"), 0.0]] * n},
            "points.uv_left: has a value that is not a finite number",
        ),
        ({k: v for k, v in good.items() if k != "sigma_px"}, "points: lacks 'sigma_px'"),
        ({**good, "xyz_rig_mm": "many"}, "points.xyz_rig_mm: must be a list"),
        ({**good, "rejected": {"small": -1}}, "points.rejected: must map a reason to a count"),
        ({**good, "group": [0] * (n + 1)}, f"points.group: must be {n} integer(s)"),
        ([], "points: must be an object"),
    ]
    for data, want in bad:
        with pytest.raises(ValueError, match="^frames\\[0\\]") as info:
            parse_points(data, revolution=0, azimuth_index=0, where="frames[0]")
        assert want in str(info.value), (want, str(info.value))
