"""Smoke and plumbing tests of the heap (SPEC §2a) and triaxial (SPEC §2b) scenes.

The physics (Table 1 angles, rate independence of ψ) is checked by full runs outside the test suite; here each
scene runs end to end on a few hundred grains for a few hundred steps, the parameters are validated, and the
heap's angle extraction is checked on synthetic heaps of known slope (tolerance 1°, the brief's bound; the
synthetic surface grains' heights carry 0-0.1 D of noise, which moves a least-squares slope over a 10 D flank by far
less than that).
"""
import dataclasses
import json
import math
import re

import numpy as np
import pytest

from dem.__main__ import main
from dem.scenes.heap import HeapParameters, build, heap_repose_angle, lattice, run_heap
from dem.scenes.parameters import declared, validate
from dem.scenes.triaxial import TriaxialParameters, run_triaxial

COMMON_KEYS = ("settings", "engine_version", "physics_version", "git_commit", "git_dirty", "host", "wall_seconds",
               "particle_steps", "ended_by", "status", "warnings", "start_utc", "end_utc")


# ---------------------------------------------------------------------------------------------------------------
# heap
# ---------------------------------------------------------------------------------------------------------------

def test_heap_defaults_follow_table_1():
    for D, mu_r in ((0.002, 0.05), (0.005, 0.04), (0.01, 0.02)):
        p = HeapParameters(D=D)
        assert p.mu_r == mu_r
        assert p.mu_r_w == pytest.approx(2 * mu_r, rel=1e-12)
        assert p.mu_s == 0.4 and p.mu_s_w == pytest.approx(0.6, rel=1e-12)
        assert p.k_n == 1e6 and p.k_t == pytest.approx(2 / 7 * 1e6, rel=1e-12)
        assert p.restitution == 0.2 and p.alpha_t == 1.0 and p.density == 2500.0
        assert p.n_grains == 10640
        assert p.dt == pytest.approx(p.contact_duration / 50, rel=1e-12)
    # any other D is allowed when mu_r is given
    assert HeapParameters(D=0.003, mu_r=0.03).mu_r_w == pytest.approx(0.06, rel=1e-12)


def test_heap_geometry_and_lattice():
    p = HeapParameters(fidelity="smoke")
    sim, geo = build(p)
    D = p.D
    pts = lattice(p)
    assert pts.shape == (300, 3)
    # inside the reservoir, clear of the plate and of each other
    assert np.all(np.abs(pts[:, 0]) + D / 2 <= geo["half_width"])
    assert np.all(np.abs(pts[:, 1]) + D / 2 <= geo["half_thickness"])
    assert pts[:, 2].min() > D / 2
    d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2) + np.eye(len(pts)) * 1e9
    assert d.min() >= D
    walls = sim.walls
    assert walls[geo["walls"]["gate_left"]]["remove_at"] == pytest.approx(p.t_open)
    assert walls[geo["walls"]["gate_right"]]["remove_at"] == pytest.approx(p.t_open)
    assert walls[geo["walls"]["side_left"]]["lower"][2] == pytest.approx(5 * D)   # the gate's height L_g
    assert walls[geo["walls"]["collector"]]["point"][2] == pytest.approx(-20 * D)
    assert 2 * geo["half_width"] == pytest.approx(20 * D) and 2 * geo["half_thickness"] == pytest.approx(12 * D)


def _synthetic_heap(phi_left, phi_right, D=0.005, half_width=0.05, seed=3):
    """Grains filling a ridge with flank angles phi_left, phi_right [deg], plus grains off the plate."""
    rng = np.random.default_rng(seed)
    r = D / 2
    x = np.linspace(-half_width + r, half_width - r, 400)
    # the centres of the surface grains lie on lines of the given slopes, from one radius above the plate edge
    surface = r + np.where(x < 0, (x + half_width - r) * math.tan(math.radians(phi_left)),
                           (half_width - r - x) * math.tan(math.radians(phi_right)))
    y = rng.uniform(-0.03, 0.03, x.size)
    top = np.stack([x, y, surface + rng.uniform(0.0, 0.1 * D, x.size)], axis=1)
    inner_x = rng.uniform(-half_width + r, half_width - r, 3000)
    inner_surface = np.interp(inner_x, x, surface)
    inner = np.stack([inner_x, rng.uniform(-0.03, 0.03, inner_x.size),
                      r + rng.uniform(0, 1, inner_x.size) * (inner_surface - r - 0.2 * D).clip(0.0)], axis=1)
    # falling past the gates or below the plate: not part of the heap
    gone = np.array([[half_width + r, 0.0, 8 * D], [-half_width - 2 * r, 0.0, 0.5 * D], [0.0, 0.0, -3 * D]])
    return np.vstack([top, inner, gone]), r, top.shape[0] + inner.shape[0]


@pytest.mark.parametrize("phi_left, phi_right", [(25.0, 25.0), (18.0, 32.0)])
def test_heap_angle_of_synthetic_heap(phi_left, phi_right):
    pos, r, n_on_plate = _synthetic_heap(phi_left, phi_right)
    got = heap_repose_angle(pos, r, half_width=0.05)
    assert got["phi_left_deg"] == pytest.approx(phi_left, abs=1.0)
    assert got["phi_right_deg"] == pytest.approx(phi_right, abs=1.0)
    assert got["phi_deg"] == pytest.approx(0.5 * (phi_left + phi_right), abs=1.0)
    assert got["n_left"] == n_on_plate
    assert len(got["flanks"]["left"]["points"]) == 10


def test_heap_angle_of_empty_plate_is_nan():
    got = heap_repose_angle(np.array([[0.0, 0.0, -0.02]]), 0.0025, half_width=0.05)
    assert math.isnan(got["phi_deg"]) and got["n_left"] == 0


def test_heap_smoke_run_writes_result(tmp_path):
    # soft springs for a long step, the gates open after 50 steps: the whole pipeline runs in 300 steps
    p = HeapParameters(fidelity="smoke", k_n=1e4)
    p = HeapParameters(fidelity="smoke", k_n=1e4, t_open=50 * p.dt)
    result = run_heap(p, tmp_path, max_steps=300)
    on_disk = json.loads((tmp_path / "result.json").read_text())
    for key in COMMON_KEYS + ("phi_deg", "phi_left_deg", "phi_right_deg", "n_left", "n_grains", "flanks", "dt",
                              "kinetic_energy_before_open", "removed_count"):
        assert key in on_disk, key
    assert result["status"] == "ok"
    assert result["ended_by"] == "max_steps"
    assert result["particle_steps"] == 300 * 300
    assert on_disk["settings"]["thickness_in_D"] == 12.0
    lines = (tmp_path / "heap_final.csv").read_text().splitlines()
    assert lines[0] == "id,x,y,z,radius,on_plate" and len(lines) == 301
    assert (tmp_path / "heap_kinetic_energy.csv").exists()


@pytest.mark.parametrize("kwargs, name", [({"D": 0.0}, "D"), ({"D": 0.003}, "mu_r"), ({"mu_s": -0.1}, "mu_s"),
                                          ({"mu_r": -1.0}, "mu_r"), ({"n_grains": 1.5}, "n_grains"),
                                          ({"thickness_in_D": 0.5}, "thickness_in_D"), ({"k_n": 0}, "k_n"),
                                          ({"restitution": 1.5}, "restitution"), ({"fidelity": "fast"}, "fidelity"),
                                          ({"dt": 1.0}, "dt"), ({"max_time": -1.0}, "max_time")])
def test_heap_parameter_errors_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        HeapParameters(**kwargs)


# ---------------------------------------------------------------------------------------------------------------
# triaxial
# ---------------------------------------------------------------------------------------------------------------

def test_triaxial_rate_from_inertial_number():
    p = TriaxialParameters(inertial_number=1e-3)
    # I = eps_dot D sqrt(rho / p)  ->  eps_dot = 1e-3 / (0.1 * sqrt(2500 / 1e5))
    assert p.strain_rate == pytest.approx(1e-3 / (0.1 * math.sqrt(2500 / 1e5)), rel=1e-12)
    assert p.n_grains == 8000


def test_triaxial_smoke_run_writes_result(tmp_path):
    p = TriaxialParameters(fidelity="smoke", lattice_spacing=1.05, max_axial_strain=0.01, record_strain=0.001)
    result = run_triaxial(p, tmp_path, max_steps=300)
    on_disk = json.loads((tmp_path / "result.json").read_text())
    for key in COMMON_KEYS + ("psi_peak", "psi_res", "eta_peak", "eta_res", "inertial_number",
                              "inertial_number_measured", "strain_rate", "isotropic", "series", "n_grains"):
        assert key in on_disk, key
    assert result["status"] == "ok"
    assert result["isotropic"]["ended_by"] == "max_steps"
    assert result["ended_by"] == "max_steps"
    assert result["n_grains"] == 216
    header = (tmp_path / "triaxial_stress_strain.csv").read_text().splitlines()[0]
    assert header == "t,eps_z,eps_v,sigma_x,sigma_y,sigma_z,p,q,q_over_p,n_contacts_walls"


@pytest.mark.parametrize("kwargs, name", [({"mu_s": -0.1}, "mu_s"), ({"mu_r": -0.1}, "mu_r"),
                                          ({"inertial_number": 0.0}, "inertial_number"),
                                          ({"max_axial_strain": 0.9}, "max_axial_strain"),
                                          ({"n_grains": 3}, "n_grains"), ({"servo_gain": 2.0}, "servo_gain"),
                                          ({"confining_pressure": -1.0}, "confining_pressure"),
                                          ({"fidelity": "fast"}, "fidelity")])
def test_triaxial_parameter_errors_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TriaxialParameters(**kwargs)


# ---------------------------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, name", [(["run", "heap", "--D", "0.003"], "mu_r"),
                                        (["run", "heap", "--D", "-1"], "D must lie in"),
                                        (["run", "triaxial", "--inertial-number", "0.5"], "inertial_number"),
                                        (["run", "triaxial", "--mu-s", "-1"], "mu_s")])
def test_cli_rejects_bad_arguments_by_name(argv, name, tmp_path, capsys):
    assert main(argv + ["--out", str(tmp_path)]) == 2
    assert name in capsys.readouterr().err
    assert not (tmp_path / "result.json").exists()


# ---------------------------------------------------------------------------------------------------------------
# declared parameters
# ---------------------------------------------------------------------------------------------------------------

SCENE_PARAMETERS = (HeapParameters, TriaxialParameters)


@pytest.mark.parametrize("cls", SCENE_PARAMETERS, ids=lambda cls: cls.__name__)
def test_every_parameter_is_declared_with_unit_and_description(cls):
    specs = declared(cls)
    assert list(specs) == [f.name for f in dataclasses.fields(cls)]
    for name, spec in specs.items():
        assert spec.unit and spec.doc, name
        assert (spec.choices is None) == (name != "fidelity"), name


def _bounds():
    """(class, field, "low" or "high") for every declared numeric bound."""
    for cls in SCENE_PARAMETERS:
        for name, spec in declared(cls).items():
            if spec.choices is None and spec.kind in (int, float):
                for side in ("low", "high"):
                    if getattr(spec, side) is not None:
                        yield pytest.param(cls, name, side, id=f"{cls.__name__}.{name}.{side}")


def _just_outside(spec, side):
    """The value nearest the bound on its wrong side: the bound itself if it is open."""
    bound = getattr(spec, side)
    if getattr(spec, f"{side}_open"):
        return bound
    if spec.kind is int:
        return bound - 1 if side == "low" else bound + 1
    return math.nextafter(float(bound), -math.inf if side == "low" else math.inf)


@pytest.mark.parametrize("cls, name, side", list(_bounds()))
def test_a_value_just_outside_a_declared_bound_is_refused_by_name(cls, name, side):
    spec = declared(cls)[name]
    with pytest.raises(ValueError, match=rf"^{name} must"):
        cls(**{name: _just_outside(spec, side)})


@pytest.mark.parametrize("cls", SCENE_PARAMETERS, ids=lambda cls: cls.__name__)
def test_every_default_is_accepted(cls):
    filled = cls()
    for f in dataclasses.fields(cls):
        # the declared default, and the value a default of None is filled with, passed explicitly
        assert getattr(cls(**{f.name: f.default}), f.name) == getattr(filled, f.name)
        assert cls(**{f.name: getattr(filled, f.name)}) == filled


@pytest.mark.parametrize("cls, field", [(cls, f) for cls in SCENE_PARAMETERS for f in dataclasses.fields(cls)],
                         ids=lambda x: getattr(x, "__name__", getattr(x, "name", None)))
def test_none_is_refused_where_no_default_fills_it(cls, field):
    if field.default is None:
        cls(**{field.name: None})  # filled from the preset or from other fields
    else:
        with pytest.raises(ValueError, match=rf"^{field.name} must"):
            cls(**{field.name: None})


def test_validation_edge_cases():
    # an integer seed has no upper bound in the heap, however large (a float conversion would overflow)
    assert HeapParameters(seed=10**30).seed == 10**30
    with pytest.raises(ValueError, match="^seed must"):
        TriaxialParameters(seed=2**63)
    # a name that is not declared is a programming error, not a bad value
    with pytest.raises(TypeError, match="thickness_in_d"):
        validate(HeapParameters(), ("thickness_in_d",))


def _help_entries(text):
    """The options of an argparse help text, by flag, each with its whitespace collapsed."""
    options = text.split("\noptions:\n", 1)[1]
    return {entry.split()[0].rstrip(","): " ".join(entry.split()) for entry in re.split(r"\n(?=  -)", options)}


HEAP_CLI_FLAGS = {"--D": "D", "--mu-s": "mu_s", "--mu-r": "mu_r", "--k-n": "k_n", "--n-grains": "n_grains",
                  "--thickness-in-d": "thickness_in_D", "--t-open": "t_open", "--max-time": "max_time",
                  "--dt": "dt", "--seed": "seed", "--fidelity": "fidelity"}
TRIAXIAL_CLI_FLAGS = {"--mu-s": "mu_s", "--mu-r": "mu_r", "--n-grains": "n_grains",
                      "--inertial-number": "inertial_number", "--max-axial-strain": "max_axial_strain",
                      "--k-n": "k_n", "--dt": "dt", "--seed": "seed", "--fidelity": "fidelity"}
OTHER_CLI_FLAGS = ("--max-steps", "--threads", "--no-progress", "--out", "--resume")


@pytest.mark.parametrize("scene, cls, flags", [("heap", HeapParameters, HEAP_CLI_FLAGS),
                                               ("triaxial", TriaxialParameters, TRIAXIAL_CLI_FLAGS)])
def test_cli_help_shows_the_unit_range_and_default_of_each_setting(scene, cls, flags, capsys):
    with pytest.raises(SystemExit) as info:
        main(["run", scene, "--help"])
    assert info.value.code == 0
    entries = _help_entries(capsys.readouterr().out)
    scene_only = {"--production"} if scene == "heap" else set()  # the heap of the slit-dam grains
    assert set(entries) == {"-h"} | set(flags) | set(OTHER_CLI_FLAGS) | scene_only
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    for flag, name in flags.items():
        spec, entry = declared(cls)[name], entries[flag]
        assert spec.doc in entry, flag
        if spec.unit != "-":
            assert f"[{spec.unit}]" in entry, flag
        if spec.choices is None:
            assert f"in {spec.interval()}" in entry, flag
        if defaults[name] is None:
            assert spec.default_doc and f"(default: {spec.default_doc})" in entry, flag
        else:
            assert f"(default {defaults[name]})" in entry, flag


@pytest.mark.parametrize("scene, module, cls, flags", [
    ("heap", "dem.scenes.heap.run_heap", HeapParameters,
     ["--D", "0.01", "--mu-s", "0.5", "--mu-r", "0.03", "--k-n", "2e5", "--n-grains", "500", "--thickness-in-d", "8",
      "--t-open", "0.1", "--max-time", "0.5", "--dt", "1e-6", "--seed", "4", "--fidelity", "smoke"]),
    ("triaxial", "dem.scenes.triaxial.run_triaxial", TriaxialParameters,
     ["--mu-s", "0.3", "--mu-r", "0.01", "--n-grains", "125", "--inertial-number", "1e-3", "--max-axial-strain",
      "0.2", "--k-n", "2e5", "--dt", "1e-4", "--seed", "4", "--fidelity", "smoke"])])
def test_cli_setting_flags_reach_the_parameters(scene, module, cls, flags, monkeypatch, tmp_path):
    seen = []

    def fake_run(params, out, **kwargs):
        seen.append(params)
        return {"status": "ok"}

    monkeypatch.setattr(module, fake_run)
    # without flags: the declared defaults
    assert main(["run", scene, "--out", str(tmp_path)]) == 0
    assert seen.pop() == cls()
    assert main(["run", scene, "--out", str(tmp_path)] + flags) == 0
    names = dict(HEAP_CLI_FLAGS if scene == "heap" else TRIAXIAL_CLI_FLAGS)
    expected = {names[flag]: value for flag, value in zip(flags[::2], flags[1::2])}
    specs = declared(cls)
    assert seen.pop() == cls(**{name: value if specs[name].choices else specs[name].kind(value)
                                for name, value in expected.items()})


def test_triaxial_smoke_measurements_are_finite_and_consistent_with_the_stress_record(tmp_path):
    # long enough (1000 steps per phase) for loaded axial records; the values are checked against the record by
    # hand: ψ from η by sin ψ = 3η / (6 + η) (triaxial compression, article Eq. 2), I = ε̇ D sqrt(ρ / p̄)
    import csv
    p = TriaxialParameters(fidelity="smoke", lattice_spacing=1.05, max_axial_strain=0.01, record_strain=0.0002)
    result = run_triaxial(p, tmp_path, max_steps=1000)
    assert result["status"] == "ok"
    for key in ("psi_peak", "psi_res", "eta_peak", "eta_res", "inertial_number_measured", "p_mean"):
        assert math.isfinite(result[key]), key
    assert 0.0 <= result["psi_res"] <= result["psi_peak"] <= 90.0
    eta = result["eta_peak"]
    assert result["psi_peak"] == pytest.approx(math.degrees(math.asin(3.0 * eta / (6.0 + eta))), abs=1e-9)
    with open(tmp_path / "triaxial_stress_strain.csv") as fh:
        rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]
    loaded = [r for r in rows if r["p"] > 0.0]
    assert len(loaded) >= 4 and all(math.isfinite(r[k]) for r in rows for k in r)
    assert max(r["eps_z"] for r in rows) > 0.0  # the axial phase compressed the sample
    p_mean = sum(r["p"] for r in loaded) / len(loaded)
    assert result["p_mean"] == pytest.approx(p_mean, rel=1e-12)
    expected_i = p.strain_rate * p.D * math.sqrt(p.density / p_mean)
    assert result["inertial_number_measured"] == pytest.approx(expected_i, rel=1e-12)


def test_heap_smoke_angle_is_finite_and_the_mean_of_its_flanks(tmp_path):
    p = HeapParameters(fidelity="smoke", k_n=1e4)
    p = HeapParameters(fidelity="smoke", k_n=1e4, t_open=50 * p.dt)
    result = run_heap(p, tmp_path, max_steps=3000)
    left, right = result["phi_left_deg"], result["phi_right_deg"]
    assert math.isfinite(left) and math.isfinite(right) and 0.0 <= min(left, right) and max(left, right) < 90.0
    assert result["phi_deg"] == pytest.approx(0.5 * (left + right), rel=1e-12)
    for name in ("left", "right"):
        flank = result["flanks"][name]
        slope = np.polyfit(np.asarray(flank["points"])[:, 0], np.asarray(flank["points"])[:, 1], 1)[0]
        assert flank["phi_deg"] == pytest.approx(math.degrees(math.atan(abs(slope))), abs=1e-6)


@pytest.mark.parametrize("scene", ["slit-dam", "heap", "triaxial"])
def test_every_flag_of_a_scene_says_its_default(scene, capsys):
    with pytest.raises(SystemExit):
        main(["run", scene, "--help"])
    entries = _help_entries(capsys.readouterr().out)
    for flag, entry in entries.items():
        if flag != "-h":
            assert "default" in entry or "required" in entry, entry
    assert "1 to" in entries["--threads"] and "this machine's cores" in entries["--threads"]
