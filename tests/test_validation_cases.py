"""Small versions of the validation cases (the full ones are experiments/buchner_wall_pressure.py
and experiments/spheric_test2.py): the shipped scene files hold the benchmarks' geometry and
sensors, and a coarse Buchner dam break reads a hydrostatic-consistent wall pressure and its
impact on the downstream wall in a loose window around the experiment's."""
import dataclasses
import math

import numpy as np
import pytest

import jaxsph
from jaxsph.scenes import scenefile

G, RHO0 = 9.81, 1000.0
H = 0.6  # Buchner / Colagrossi & Landrini column height, m


def test_buchner_scene_holds_the_benchmark():
    scene = scenefile.load_scene("buchner_dambreak")
    v = scene.values
    assert scene.builder == "dambreak" and v.get("dim", 2) == 2  # (2: the default, not repeated)
    assert (v["width"], v["height"]) == (2 * H, H)
    assert v["tank_length"] == pytest.approx(5.366 * H) and v["tank_height"] == pytest.approx(3 * H)
    assert v["boundary_pressure"] == "adami"
    assert scene.output().t_end == pytest.approx(7.5 / math.sqrt(G / H), rel=1e-3)
    # P1: on the downstream wall at y = 0.2H, dx/2 inside the fluid at the file's dx
    (p1,) = scene.probes().pressure
    face = round(v["tank_length"] / v["dx"]) * v["dx"]
    assert p1 == pytest.approx(tuple(jaxsph.wall_probe([face, 0.2 * H], [-1, 0], v["dx"])))


def test_spheric_test2_scene_holds_the_benchmark():
    """Kleefsman et al. (2005) in the library's axes (y up, z across from 0): the benchmark's
    (x, y, z) is (x, z − 0.5, y) here."""
    scene = scenefile.load_scene("spheric_test2")
    v = scene.values
    assert scene.builder == "custom" and v["dim"] == 3
    assert (v["tank_length"], v["tank_height"], v["depth"]) == (3.22, 1.0, 1.0)
    (water,) = v["fluid"]
    assert water == {"lower": [1.992, 0.0, 0.0], "upper": [3.22, 0.55, 1.0]}
    (box,) = v["obstacles"]
    assert box["lower"] == pytest.approx([0.6635, 0.0, 0.5 - 0.2015])
    assert box["upper"] == pytest.approx([0.8245, 0.161, 0.5 + 0.2015])
    assert scene.probes().gauge == ((0.496, 0.5), (0.992, 0.5), (1.488, 0.5), (2.638, 0.5))
    # at the file's dx (3.22 m / 100) the water is 0.675 m³, the box a shell of samples
    est = scene.estimate()
    bare = scenefile.load_scene("spheric_test2")
    bare = dataclasses.replace(bare, values={k: x for k, x in v.items() if k != "obstacles"})
    assert est["n_boundary"] > bare.estimate()["n_boundary"]
    assert est["dx"] == pytest.approx(0.0322)
    assert est["n_fluid"] * 0.0322**3 == pytest.approx(1.228 * 0.55, rel=0.03)


@pytest.fixture(scope="module")
def coarse_buchner():
    """The Buchner scene at dx = 0.046 m (338 particles; the tank stays 3.22 m long) to
    T = 3.1, wall probes on both walls."""
    case = scenefile.load_scene("buchner_dambreak").with_overrides({"dx": 0.046}).build()
    dx = case.config.dx
    face = float(case.geometry["tank_upper"][0])
    case = jaxsph.with_probes(case, jaxsph.Probes(pressure=[
        jaxsph.wall_probe([face, 0.2 * H], [-1, 0], dx),   # P1
        jaxsph.wall_probe([0.0, 0.2 * H], [1, 0], dx)]))   # the back wall, under the column
    scale = math.sqrt(G / H)
    result = jaxsph.simulate(case, t_end=3.1 / scale, out=None, progress=False)
    T = np.asarray(result.observables["time"]) * scale
    P = np.asarray(result.observables["probe_pressure"]) / (RHO0 * G * H)
    return T, P


def test_coarse_buchner_back_wall_reads_the_hydrostatic_column(coarse_buchner):
    """Before the column has fallen far (T ≤ 0.5) the back wall at 0.2H under 0.8H of
    water reads about 0.8 ρgH (less as the column drains: Ritter's solution gives the
    back-wall depth h/H = (2/3)² ≈ 0.44 at the face once the wave has passed)."""
    T, P = coarse_buchner
    early = (T > 0.2) & (T < 0.5)
    back = P[early, 1].mean()
    assert 0.5 < back < 0.95, back


def test_coarse_buchner_impact_on_p1(coarse_buchner):
    """P1 reads nothing until the front arrives, then rises past 0.1 ρgH within ±15 % of the
    experiment's T = 2.48 (the full-resolution run: within 5 %), to an impact level of the
    experiment's order (0.55–0.69 for 2.7 ≤ T ≤ 3.0)."""
    T, P = coarse_buchner
    assert np.all(P[T < 2.0, 0] == 0.0)
    k = max(1, round(0.1 / float(np.median(np.diff(T)))))
    smooth = np.convolve(P[:, 0], np.ones(k) / k, mode="same")
    arrived = T[np.flatnonzero(smooth >= 0.1)[0]]
    assert abs(arrived / 2.48 - 1) < 0.15, arrived
    late = smooth[(T > 2.7) & (T < 3.0)].mean()
    assert 0.25 < late < 1.2, late


def test_coarse_spheric_test2_surge_reaches_the_gauges_in_order():
    """The SPHERIC scene at dx = 0.1 m (720 particles) to 0.5 s: the reservoir gauge H4
    falls, the surge reaches H3 and then H2 (measured: 0.215 and 0.367 s; this coarse run
    within a loose 0.1 / 0.15 s, the dx = 0.0322 m run within 0.05 s) and not yet H1 behind
    the box (measured 0.92 s)."""
    case = scenefile.load_scene("spheric_test2").with_overrides({"dx": 0.1}).build()
    result = jaxsph.simulate(case, t_end=0.5, out=None, progress=False)
    t = np.asarray(result.observables["time"])
    h = np.asarray(result.observables["probe_gauge"])  # (steps, 4): H1 … H4, m

    def arrival(k):
        wet = np.flatnonzero(h[:, k] >= 0.02)
        return t[wet[0]] if wet.size else np.inf

    assert h[0, 3] > 0.5 and h[-1, 3] < 0.5  # the column at H4 is draining
    assert abs(arrival(2) - 0.215) < 0.1, arrival(2)
    assert abs(arrival(1) - 0.367) < 0.15, arrival(1)
    assert arrival(2) < arrival(1) and np.all(h[:, 0] < 0.02)


def test_reference_tables_ship_with_the_package():
    """The experiments and tests read the package's copies (a clone need not have
    ../shared); where the project's shared folder is present they must equal it."""
    from pathlib import Path

    from jaxsph.run.analysis import REFERENCE_TABLES, reference_data

    shared = Path(__file__).resolve().parents[2] / "shared" / "data"
    for name in REFERENCE_TABLES:
        text = reference_data(name).read_text()
        assert text.lstrip().startswith("#"), name  # the source header travels with it
        if (shared / name).exists():
            assert text == (shared / name).read_text(), name
    with pytest.raises(ValueError, match="no reference table"):
        reference_data("ghia.csv")
