import pytest
import yaml

from animrecon.config import SECTIONS, build_section, default_config_yaml, read_config_file
from animrecon.errors import ConfigError


def test_default_yaml_parses_back_to_the_defaults(tmp_path):
    text = default_config_yaml()
    assert "# 3D-PCK distance threshold" in text
    (tmp_path / "a.yaml").write_text(text)
    data = read_config_file(tmp_path / "a.yaml")
    assert set(data) == set(SECTIONS)
    for name, cls in SECTIONS.items():
        assert build_section(name, ("f", data[name])) == cls()


def test_layers_in_order():
    cfg = build_section("evaluate", ("file", {"pck_threshold": 0.5, "reprojection_points": 10}),
                        ("command line", {"pck_threshold": 0.1, "reprojection_points": None}))
    assert cfg.pck_threshold == 0.1 and cfg.reprojection_points == 10
    assert cfg.violation_deg == [0.0, 10.0, 20.0, 30.0]


def test_unknown_key_did_you_mean(tmp_path):
    (tmp_path / "a.yaml").write_text("evaluate:\n  pck_treshold: 0.2\n")
    with pytest.raises(ConfigError, match=r"a\.yaml: evaluate: unknown key 'pck_treshold' \(did you mean 'pck_threshold'\?\)"):
        read_config_file(tmp_path / "a.yaml")


def test_unknown_section(tmp_path):
    (tmp_path / "a.yaml").write_text("evalute: {}\n")
    with pytest.raises(ConfigError, match=r"unknown key 'evalute' \(did you mean 'evaluate'\?\)"):
        read_config_file(tmp_path / "a.yaml")


@pytest.mark.parametrize("text,message", [
    ("pose:\n  frames: many\n", r"pose\.frames: expected int, got 'many'"),
    ("pose:\n  write_meshes: 1\n", r"pose\.write_meshes: expected bool"),
    ("project:\n  device: gpu\n", r"project\.device: expected 'auto' \| 'cpu' \| 'cuda'"),
    ("evaluate:\n  violation_deg: [1, x]\n", r"evaluate\.violation_deg\[1\]: expected float"),
    ("pose: 3\n", "section 'pose' must be a mapping"),
    ("- a\n", "expected a mapping of sections"),
    ("pose: [\n", "not valid YAML"),
])
def test_bad_values_are_named(tmp_path, text, message):
    (tmp_path / "a.yaml").write_text(text)
    with pytest.raises(ConfigError, match=message):
        read_config_file(tmp_path / "a.yaml")


def test_int_widens_to_float():
    assert build_section("evaluate", ("x", {"pck_threshold": 1})).pck_threshold == 1.0
    assert isinstance(build_section("evaluate", ("x", {"pck_threshold": 1})).pck_threshold, float)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.yaml: config file not found"):
        read_config_file(tmp_path / "nope.yaml")


def test_every_field_has_help():
    import dataclasses

    for cls in SECTIONS.values():
        assert cls.__doc__
        for f in dataclasses.fields(cls):
            assert f.metadata.get("help"), f"{cls.__name__}.{f.name} has no help"
    assert yaml.safe_load(default_config_yaml())["project"]["device"] == "auto"


def test_a_former_default_in_an_old_project_is_pointed_out(tmp_path, capsys):
    """animrecon init used to write lambda_t: 1.0 into every project; such a project is told
    the default is now auto (once), and keeps what it says."""
    import yaml

    from animrecon.project import Project, init_project

    init_project(tmp_path / "old")
    (tmp_path / "old" / "animrecon.yaml").write_text(yaml.safe_dump({"triangulate": {"lambda_t": 1.0, "kernel": "huber"}}))
    project = Project(tmp_path / "old")
    assert project.config("triangulate").lambda_t == 1.0
    project.config("triangulate")
    err = capsys.readouterr().err
    assert err.count("sets triangulate.lambda_t: 1.0 (the default is now auto)") == 1 and "kernel" not in err


def test_set_overrides_the_file_for_one_command(tmp_path, capsys):
    """--set SECTION.KEY=VALUE (YAML values) over animrecon.yaml; checked as a file's keys are."""
    from animrecon.config import parse_settings
    from animrecon.project import Project, init_project
    from tests.helpers import one_line_error

    init_project(tmp_path)
    p = Project(tmp_path, settings=parse_settings(["fit.stage1_iters=7", "clean_cloud.up=[0, 1, 0]"]))
    assert p.config("fit").stage1_iters == 7 and p.config("clean_cloud").up == [0, 1, 0]
    assert p.config("fit").stage2_iters == Project(tmp_path).config("fit").stage2_iters
    for bad, said in (("fit.stage1_iter=7", "did you mean 'stage1_iters'"), ("fitt.stage1_iters=7", "did you mean 'fit'"),
                      ("fit=7", "expected SECTION.KEY=VALUE"), ("fit.stage1_iters=-3", "stage1_iters")):
        one_line_error(capsys, ["--set", bad, "-p", tmp_path, "evaluate"], "--set", said)
    # the --no-* ablations are a config field too
    one_line_error(capsys, ["--set", "fit.ablate=[sym, wings]", "-p", tmp_path, "fit"], "fit.ablate", "cannot switch off 'wings'")


def test_the_fitters_settings_take_every_default_from_the_config():
    """One source of defaults: each fitter's settings are its config section's values by name."""
    import dataclasses

    from animrecon.config import FitConfig, FitPointsConfig, TrackGSConfig, settings_for
    from animrecon.fitting.multiview import TERMS as FIT_TERMS, FitSettings
    from animrecon.fitting.points import TERMS as POINT_TERMS, PointsSettings
    from animrecon.fitting.track import TrackSettings

    for cls, cfg, terms in ((FitSettings, FitConfig(), FIT_TERMS), (PointsSettings, FitPointsConfig(), POINT_TERMS),
                            (TrackSettings, TrackGSConfig(), ())):
        assert all(f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
                   for f in dataclasses.fields(cls)), cls
        s = settings_for(cls, cfg, terms)
        for f in dataclasses.fields(cls):
            expected = {k: getattr(cfg, f"w_{k}") for k in terms} if f.name == "weights" else getattr(cfg, f.name)
            assert getattr(s, f.name) == expected, (cls, f.name)
