"""The .tir reader and the MF 5.2 / PAC2002 forces of :mod:`jaxslip.tires.tir`.

The reference values are computed here, step by step with :mod:`math`, from the published
equations (Pacejka, Tire and Vehicle Dynamics, 2nd ed. 2006, Sec. 4.3.2, MF 5.2 form), with
the 60 psi file's coefficients typed in by hand (so the reader is checked too).
"""

import dataclasses
import math
import os
import pathlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

from jaxslip.tires.tir import (
    BUILTIN_TIR_FILES,
    MagicFormula52,
    TirFormatError,
    builtin_tir,
    parse_tir,
    read_tir,
)

FILES = {
    # name: (n_keys, PROPERTY_FILE_FORMAT, FNOMIN, (FZMIN, FZMAX), (ALPMIN, ALPMAX))
    "335_65R22_5_G275MSA_40psi": (155, "MF_05", 16929.0, (8353.0, 23809.0), (-0.19675, 0.20054)),
    "335_65R22_5_G275MSA_60psi": (158, "PAC2002", 21674.0, (10752.0, 30578.0), (-0.19499, 0.19769)),
    "335_65R22_5_G275MSA_70psi": (155, "MF_05", 24046.0, (11951.0, 33962.0), (-0.19366, 0.19626)),
    "335_65R22_5_G275MSA_95psi": (155, "MF_05", 29912.0, (8852.0, 42193.0), (-0.19392, 0.19687)),
}
_ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED = next(
    (
        p
        for p in (_ROOT / "shared" / "data" / "tir", _ROOT.parent / "shared" / "data" / "tir")
        if p.is_dir()
    ),
    _ROOT / "shared" / "data" / "tir",
)  # the source copies, where a checkout has them

# The 60 psi (PAC2002) file's coefficients, typed from the file.
C60 = dict(
    FNOMIN=21674.0, LFZO=1.0,
    PCX1=1.4, PDX1=0.93385, PDX2=-0.043779, PEX1=-5.8966, PEX2=-7.0247, PEX3=-0.21695,
    PEX4=0.0, PKX1=7.5991, PKX2=2.0158e-5, PKX3=-0.11869, PHX1=0.0, PHX2=0.0, PVX1=0.0,
    PVX2=0.0, PDX3=0.0,
    PCY1=1.2742, PDY1=-0.73151, PDY2=0.10076, PDY3=-1.6121, PEY1=0.069355, PEY2=-0.045834,
    PEY3=0.23519, PEY4=89.965, PKY1=-12.265, PKY2=2.3291, PKY3=0.39846, PHY1=4.1814e-3,
    PHY2=1.9571e-3, PHY3=-0.038875, PVY1=7.8979e-3, PVY2=-3.3858e-3, PVY3=-0.21044,
    PVY4=-0.13928,
    RBX1=10.0, RBX2=6.0, RBX3=0.0, RCX1=1.0, REX1=0.0, REX2=0.0, RHX1=0.0,
    RBY1=0.0, RBY2=0.0, RBY3=0.0, RBY4=0.0, RCY1=0.0, REY1=0.0, REY2=0.0, RHY1=0.0, RHY2=0.0,
    RVY1=0.0, RVY2=0.0, RVY3=0.0, RVY4=0.0, RVY5=0.0, RVY6=0.0,
)  # fmt: skip
# Made-up values for the coefficients that the file leaves at zero, so every term is exercised.
ACTIVE = dict(
    PHX1=0.002, PHX2=-0.001, PVX1=0.01, PVX2=-0.004, PEX4=0.3, PDX3=2.0,
    RBX3=5.0, REX1=-0.3, REX2=0.2, RHX1=0.005,
    RBY1=7.0, RBY2=2.5, RBY3=0.02, RBY4=3.0, RCY1=1.05, REY1=-0.2, REY2=0.1, RHY1=0.01,
    RHY2=0.005, RVY1=0.05, RVY2=0.01, RVY3=0.2, RVY4=10.0, RVY5=1.9, RVY6=8.0,
)  # fmt: skip
EPS = 1e-6  # the MF codes' epsilon in B = K / (C D + eps), N (jaxslip.tires.tir._mf52._EPS)


def sgn(x):
    return (x > 0) - (x < 0)


def hand_fx0(c, kappa, fz, gamma):
    """Pure longitudinal force, (4.E9)-(4.E18), MF 5.2; scale factors all 1."""
    g = math.sin(gamma)  # gamma* (4.E4); gamma_x = gamma* LGAX
    Fz0 = c["FNOMIN"] * c["LFZO"]
    dfz = (fz - Fz0) / Fz0
    SHx = c["PHX1"] + c["PHX2"] * dfz
    kx = kappa + SHx
    Cx = c["PCX1"]
    mux = (c["PDX1"] + c["PDX2"] * dfz) * (1 - c["PDX3"] * g * g)
    Dx = mux * fz
    Ex = (c["PEX1"] + c["PEX2"] * dfz + c["PEX3"] * dfz**2) * (1 - c["PEX4"] * sgn(kx))
    Ex = min(Ex, 1.0)
    Kx = fz * (c["PKX1"] + c["PKX2"] * dfz) * math.exp(c["PKX3"] * dfz)
    Bx = Kx / (Cx * Dx + EPS)
    SVx = fz * (c["PVX1"] + c["PVX2"] * dfz)
    u = Bx * kx
    return Dx * math.sin(Cx * math.atan(u - Ex * (u - math.atan(u)))) + SVx


def hand_fy0(c, alpha, fz, gamma):
    """Pure lateral force, (4.E19)-(4.E28), MF 5.2 camber terms. Returns (Fy0, mu_y)."""
    a = math.tan(alpha)  # alpha* (4.E3)
    g = math.sin(gamma)
    Fz0 = c["FNOMIN"] * c["LFZO"]
    dfz = (fz - Fz0) / Fz0
    SHy = c["PHY1"] + c["PHY2"] * dfz + c["PHY3"] * g
    ay = a + SHy
    Cy = c["PCY1"]
    muy = (c["PDY1"] + c["PDY2"] * dfz) * (1 - c["PDY3"] * g * g)
    Dy = muy * fz
    Ey = (c["PEY1"] + c["PEY2"] * dfz) * (1 - (c["PEY3"] + c["PEY4"] * g) * sgn(ay))
    Ey = min(Ey, 1.0)
    Ky = (
        c["PKY1"] * Fz0 * math.sin(2 * math.atan(fz / (c["PKY2"] * Fz0))) * (1 - c["PKY3"] * abs(g))
    )
    CD = Cy * Dy
    By = Ky / (CD + (EPS if CD >= 0 else -EPS))
    SVy = fz * ((c["PVY1"] + c["PVY2"] * dfz) + (c["PVY3"] + c["PVY4"] * dfz) * g)
    u = By * ay
    return Dy * math.sin(Cy * math.atan(u - Ey * (u - math.atan(u)))) + SVy, muy


def _wcos(B, C, E, x):
    u = B * x
    return math.cos(C * math.atan(u - E * (u - math.atan(u))))


def hand_fx(c, kappa, alpha, fz, gamma):
    """Combined longitudinal force, (4.E50)-(4.E57)."""
    a, g = math.tan(alpha), math.sin(gamma)
    dfz = (fz - c["FNOMIN"]) / c["FNOMIN"]
    SHxa = c["RHX1"]
    aS = a + SHxa
    Bxa = (c["RBX1"] + c["RBX3"] * g * g) * math.cos(math.atan(c["RBX2"] * kappa))
    Cxa = c["RCX1"]
    Exa = min(c["REX1"] + c["REX2"] * dfz, 1.0)
    Gxa = _wcos(Bxa, Cxa, Exa, aS) / _wcos(Bxa, Cxa, Exa, SHxa)
    return Gxa * hand_fx0(c, kappa, fz, gamma)


def hand_fy(c, kappa, alpha, fz, gamma):
    """Combined lateral force, (4.E58)-(4.E67)."""
    a, g = math.tan(alpha), math.sin(gamma)
    dfz = (fz - c["FNOMIN"]) / c["FNOMIN"]
    fy0, muy = hand_fy0(c, alpha, fz, gamma)
    DVyk = (
        muy
        * fz
        * (c["RVY1"] + c["RVY2"] * dfz + c["RVY3"] * g)
        * math.cos(math.atan(c["RVY4"] * a))
    )
    SVyk = DVyk * math.sin(c["RVY5"] * math.atan(c["RVY6"] * kappa))
    SHyk = c["RHY1"] + c["RHY2"] * dfz
    kS = kappa + SHyk
    Byk = (c["RBY1"] + c["RBY4"] * g * g) * math.cos(math.atan(c["RBY2"] * (a - c["RBY3"])))
    Cyk = c["RCY1"]
    Eyk = min(c["REY1"] + c["REY2"] * dfz, 1.0)
    Gyk = _wcos(Byk, Cyk, Eyk, kS) / _wcos(Byk, Cyk, Eyk, SHyk)
    return Gyk * fy0 + SVyk


@pytest.fixture(scope="module")
def mf60():
    return MagicFormula52.from_tir(builtin_tir("335_65R22_5_G275MSA_60psi"))


def _with(model, **values):
    names = tuple(values)
    return eqx.tree_at(
        lambda m: tuple(getattr(m, n) for n in names),
        model,
        tuple(np.float64(values[n]) for n in names),
    )


def rel(a, b):
    return abs(float(a) - b) / max(abs(b), 1e-300)


# --------------------------------------------------------------------------- reader


@pytest.mark.parametrize("name", BUILTIN_TIR_FILES)
def test_reader_shipped_files(name):
    n_keys, fmt, fnomin, fz_range, alp_range = FILES[name]
    tir = read_tir(builtin_tir(name))
    assert tir.n_keys == n_keys == len(tir.keys())
    assert tir.file_format == fmt
    assert tir["FNOMIN"] == fnomin and tir.section_of("FNOMIN") == "VERTICAL"
    assert tir.comments["FNOMIN"] == "Nominal wheel load"
    assert tir["LONGVL"] == 16.5 and tir.section_of("LONGVL") == "MODEL"
    assert tir["UNLOADED_RADIUS"] == pytest.approx(0.4987 if "95" not in name else 0.4990)
    assert tir["USE_MODE"] == 4 and isinstance(tir["USE_MODE"], int)
    assert tir["FE_METHOD"] == "YES" and tir["TYRESIDE"] == "UNKNOWN"
    assert tir.units == {
        "LENGTH": "meter",
        "FORCE": "newton",
        "ANGLE": "radians",
        "MASS": "kg",
        "TIME": "second",
    }
    r = tir.ranges
    assert r["kappa"] == (-0.8, 0.0)
    assert r["fz"] == fz_range and r["alpha"] == alp_range
    assert r["gamma"][0] == pytest.approx(-0.1217, abs=1e-4)
    for section in ("LONG_SLIP_RANGE", "SLIP_ANGLE_RANGE", "INCLINATION_ANGLE_RANGE"):
        assert len(tir.sections[section]) == 2
    assert len(tir.sections["SCALING_COEFFICIENTS"]) == 26
    assert len(tir.sections["LONGITUDINAL_COEFFICIENTS"]) == 21
    assert len(tir.sections["LATERAL_COEFFICIENTS"]) == 31
    assert len(tir.sections["ALIGNING_COEFFICIENTS"]) == 30
    assert tir["PVX1"] == 0.0 and tir["PCX1"] == 1.4  # "-0.0000e+000", "1.4000e+000"
    assert tir.tables["SHAPE"].shape == (10, 2) and tir.tables["SHAPE"][-1].tolist() == [0.9, 1.0]
    assert tir.table_columns["BOTTOMING_CURVE"] == ("pen", "fz")
    assert tir.tables["BOTTOMING_CURVE"][-1].tolist() == [0.30546, 563080.0]
    assert "TIRE_VERSION:        MF-TYRE 5.0 (W-axis system)" in tir.header


def test_reader_pac2002_extra_sections():
    tir = read_tir(builtin_tir("335_65R22_5_G275MSA_60psi"))
    assert tir.header[0] == "****FED BASE TIRE MODIFIED TO OPERATING PRESSURE****"
    assert tir.sections["MDI_HEADER"] == {
        "FILE_TYPE": "tir",
        "FILE_VERSION": 3.0,
        "FILE_FORMAT": "ASCII",
    }
    curve = tir.tables["DEFLECTION_LOAD_CURVE"]
    assert tir.table_columns["DEFLECTION_LOAD_CURVE"] == ("pen", "fz")
    assert curve.shape == (21, 2)
    assert curve[0].tolist() == [0.0, 0.0] and curve[-1].tolist() == [0.1, 54758.0]
    assert tir["INFLATION_PRESSURE"] == 4.14 and tir["TEST_NUMBER"] == ""


@pytest.mark.skipif(not SHARED.is_dir(), reason="no shared/data/tir checkout")
@pytest.mark.parametrize("name", BUILTIN_TIR_FILES)
def test_shipped_copies_are_verbatim(name):
    shipped = pathlib.Path(builtin_tir(name)).read_bytes()
    assert shipped == (SHARED / f"{name}.tir").read_bytes()
    assert shipped.count(b"\r\n") == shipped.count(b"\n") > 200


def test_reader_line_endings_and_values():
    text = (
        "! header comment\n"
        "[UNITS]\n"
        "FORCE = 'newton'   $ a comment\n"
        "[MODEL]\n"
        "NAME = 'a $ b ! c'  ! trailing\n"
        "EMPTY = ''\n"
        "WORD = YES\n"
        "N = -7128\n"
        "X = 1.5d+02 $ Fortran exponent\n"
        "y = .5\n"
        "[CURVE]\n"
        "{a b}\n"
        " 1 2 \n"
        "3 4\n"
    )
    lf = parse_tir(text, source="t.tir")
    crlf = parse_tir(text.replace("\n", "\r\n"), source="t.tir")
    for tir in (lf, crlf):
        assert tir.header == (" header comment",)
        assert tir["NAME"] == "a $ b ! c" and tir["EMPTY"] == "" and tir["WORD"] == "YES"
        assert tir["N"] == -7128 and isinstance(tir["N"], int)
        assert tir["X"] == 150.0 and tir["Y"] == 0.5
        assert tir.comments["X"] == "Fortran exponent"
        assert tir.tables["CURVE"].tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert lf.sections == crlf.sections


@pytest.mark.parametrize(
    "line, lineno, why",
    [
        ("PCX1 1.4", 3, "malformed line"),
        ("PCX1 = ", 3, "malformed value of PCX1"),
        ("PCX1 = 1.4 2.0", 3, "malformed value of PCX1"),
        ("[BROKEN", 3, "malformed section header"),
        ("A = 1", 3, "key A appears twice"),
        ("1 2 3", 3, "has 3 values, not 2"),
    ],
)
def test_reader_malformed_lines(tmp_path, line, lineno, why):
    base = "[SEC]\r\nA = 1\r\n" if "values" not in why else "[SEC]\r\n1 2\r\n"
    path = tmp_path / "bad.tir"
    path.write_bytes((base + line + "\r\n[MORE]\r\nB = 2\r\n").encode())
    with pytest.raises(TirFormatError, match=why) as err:
        read_tir(path)
    assert f"{path}:{lineno}:" in str(err.value)


def test_reader_content_outside_section():
    with pytest.raises(TirFormatError, match=r"x\.tir:2: content before the first"):
        parse_tir("! c\nA = 1\n[S]\n", source="x.tir")
    with pytest.raises(TirFormatError, match="no \\[SECTION\\]"):
        parse_tir("! only comments\n", source="x.tir")


def _copy_without(tmp_path, key, replace=None):
    src = pathlib.Path(builtin_tir("335_65R22_5_G275MSA_40psi")).read_bytes().decode("latin-1")
    lines = src.split("\r\n")
    if replace is None:
        lines = [ln for ln in lines if not ln.startswith(key + " ")]
    else:
        lines = [replace if ln.startswith(key + " ") else ln for ln in lines]
    path = tmp_path / "edited.tir"
    path.write_bytes("\r\n".join(lines).encode("latin-1"))
    return path


def test_missing_required_coefficient(tmp_path):
    path = _copy_without(tmp_path, "PKY2")
    with pytest.raises(TirFormatError, match="missing required key PKY2") as err:
        MagicFormula52.from_tir(path)
    assert str(path) in str(err.value)
    # Optional ones fall back to MF-Tyre defaults.
    mf = MagicFormula52.from_tir(_copy_without(tmp_path, "LMUX"))
    assert float(mf.LMUX) == 1.0 and float(mf.PDX3) == 0.0 and float(mf.REX1) == 0.0


def test_unsupported_units_and_format(tmp_path):
    path = _copy_without(tmp_path, "ANGLE", replace="ANGLE = 'degrees'")
    with pytest.raises(TirFormatError, match="ANGLE = 'degrees' is not supported"):
        MagicFormula52.from_tir(path)
    path = _copy_without(tmp_path, "PROPERTY_FILE_FORMAT", "PROPERTY_FILE_FORMAT = 'MF_61'")
    with pytest.raises(TirFormatError, match="MF 6.x"):
        MagicFormula52.from_tir(path)
    with pytest.raises(ValueError, match="unknown built-in"):
        builtin_tir("nope")


def test_model_fields_and_check_init(mf60):
    tir = read_tir(builtin_tir("335_65R22_5_G275MSA_60psi"))
    for k in ("FNOMIN", "PCX1", "PKY1", "RBX2", "FZMAX", "LXAL"):
        assert float(getattr(mf60, k)) == tir[k]
    assert all(isinstance(x, np.ndarray) for x in jax.tree.leaves(mf60))
    assert MagicFormula52.from_tir("335_65R22_5_G275MSA_60psi").FNOMIN == mf60.FNOMIN
    with pytest.raises(ValueError, match="MagicFormula52.FNOMIN must be finite and > 0"):
        _with(mf60, FNOMIN=-1.0).__check_init__()
    kw = {f: getattr(mf60, f) for f in mf60.__dataclass_fields__ if f[0].isupper()}
    with pytest.raises(ValueError, match="MagicFormula52.KPUMIN must be finite and <="):
        MagicFormula52(**{**kw, "KPUMIN": 0.5})


# --------------------------------------------------------------------------- forces


POINTS_X = [(-0.05, 21674.0, 0.0), (-0.2, 15000.0, 0.05), (-0.01, 28000.0, -0.1)]
POINTS_Y = [(0.05, 21674.0, 0.0), (-0.1, 15000.0, 0.05), (0.15, 28000.0, -0.08)]
POINTS_C = [(-0.1, 0.08, 20000.0, 0.02), (-0.03, -0.15, 12000.0, -0.05)]


@pytest.mark.parametrize("active", [False, True], ids=["file", "all_terms"])
def test_against_hand_computed_values(mf60, active):
    c = {**C60, **ACTIVE} if active else C60
    mf = _with(mf60, **ACTIVE) if active else mf60
    for kappa, fz, gamma in POINTS_X:
        assert rel(mf.fx0(kappa, fz, gamma), hand_fx0(c, kappa, fz, gamma)) < 1e-9
    for alpha, fz, gamma in POINTS_Y:
        assert rel(mf.fy0(alpha, fz, gamma), hand_fy0(c, alpha, fz, gamma)[0]) < 1e-9
    for kappa, alpha, fz, gamma in POINTS_C:
        assert rel(mf.fx(kappa, alpha, fz, gamma), hand_fx(c, kappa, alpha, fz, gamma)) < 1e-9
        assert rel(mf.fy(kappa, alpha, fz, gamma), hand_fy(c, kappa, alpha, fz, gamma)) < 1e-9
    # Vectorised call gives the same numbers.
    k, f, g = (np.array(v) for v in zip(*POINTS_X, strict=True))
    want = [hand_fx0(c, *p) for p in POINTS_X]
    np.testing.assert_allclose(mf.fx0(k, f, g), want, rtol=1e-9)


def test_nominal_load_closed_form(mf60):
    # At Fz = FNOMIN, dfz = 0 and Fx0 = Fz PDX1 sin(PCX1 atan(B k - PEX1 (B k - atan B k)))
    # with B = PKX1 / (PCX1 PDX1): the four leading coefficients only.
    fz, k = 21674.0, -0.07
    B = 7.5991 / (1.4 * 0.93385)
    u = B * k
    want = fz * 0.93385 * math.sin(1.4 * math.atan(u + 5.8966 * (u - math.atan(u))))
    assert rel(mf60.fx0(k, fz), want) < 1e-9
    assert rel(mf60.mu_x(k, fz), want / fz) < 1e-9


@pytest.mark.parametrize("name", BUILTIN_TIR_FILES)
def test_longitudinal_peak(name):
    tir = read_tir(builtin_tir(name))
    mf = MagicFormula52.from_tir(tir)
    fz0 = tir["FNOMIN"]
    k_peak, mu_peak = mf.longitudinal_peak(fz0)
    # At the nominal load (SVx = SHx = 0) the peak is -Dx/Fz = -PDX1, reached where
    # C atan(B k - E (B k - atan(B k))) = pi/2; solve that for k by bisection.
    C, D, E = tir["PCX1"], tir["PDX1"], tir["PEX1"]
    B = tir["PKX1"] / (C * D + EPS / fz0)
    target = math.tan(math.pi / (2 * C))
    lo, hi = -0.8, 0.0  # h(u) = u - E (u - atan u) + target is monotone in u = B k
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        u = B * mid
        lo, hi = (mid, hi) if u - E * (u - math.atan(u)) + target < 0 else (lo, mid)
    assert float(mu_peak) == pytest.approx(-D, rel=1e-12)
    assert float(k_peak) == pytest.approx(0.5 * (lo + hi), abs=1e-9)
    assert -0.8 < float(k_peak) < -0.1
    # |Fx0| on a grid never exceeds the peak.
    grid = np.linspace(-0.8, 0.0, 801)
    assert np.all(np.abs(mf.mu_x(grid, fz0)) <= abs(float(mu_peak)) + 1e-12)
    # Batched loads: friction falls with load (PDX2 < 0), peak force rises.
    ks, mus = mf.longitudinal_peak(np.array(tir.ranges["fz"]))
    assert ks.shape == (2,) and abs(float(mus[0])) > abs(float(mus[1]))
    assert abs(float(mus[1])) * tir["FZMAX"] > abs(float(mus[0])) * tir["FZMIN"]


def test_physical_sanity(mf60):
    fz = 21674.0
    assert float(mf60.fx0(0.0, fz)) == 0.0  # SVx = 0 in this file
    k = np.linspace(-0.8, -1e-3, 50)
    assert np.all(np.asarray(mf60.fx0(k, fz)) < 0)  # braking slip gives a braking force
    # Slip angle reduces |Fx| (G_xa <= 1) and alpha = 0 leaves it unchanged.
    kk, aa = np.meshgrid(k, np.linspace(-0.19, 0.19, 21))
    ratio = np.asarray(mf60.fx(kk, aa, fz)) / np.asarray(mf60.fx0(kk, fz))
    assert np.all(ratio <= 1.0 + 1e-15) and np.all(ratio > 0.0) and ratio.min() < 0.7
    np.testing.assert_allclose(mf60.fx(k, 0.0, fz), mf60.fx0(k, fz), rtol=1e-15)
    # Lateral: Fy0(alpha = 0) is the offset of the shifted curve; ISO signs: alpha > 0 gives
    # Fy < 0; this file has no combined lateral coefficients, so Fy = Fy0.
    shy, svy = 4.1814e-3, fz * 7.8979e-3  # SHy = PHY1, SVy = Fz PVY1 at dfz = 0, gamma = 0
    ky = -12.265 * fz * math.sin(2 * math.atan(1 / 2.3291))
    assert float(mf60.fy0(0.0, fz)) == pytest.approx(svy + ky * shy, rel=5e-3)
    assert float(mf60.fy0(-math.atan(shy), fz)) == pytest.approx(svy, rel=1e-12)
    assert float(mf60.fy0(0.1, fz)) < 0 < float(mf60.fy0(-0.1, fz))
    np.testing.assert_array_equal(mf60.fy(-0.2, 0.1, fz), mf60.fy0(0.1, fz))
    # Load dependence: force grows with load, friction coefficient falls.
    f1, f2 = float(mf60.fx0(-0.3, 12000.0)), float(mf60.fx0(-0.3, 28000.0))
    assert f2 < f1 < 0 and f2 / 28000.0 > f1 / 12000.0
    assert float(mf60.fx0(-0.1, 0.0)) == 0.0 and float(mf60.fy(-0.1, 0.1, -5.0)) == 0.0


def test_transforms_and_gradients(mf60):
    fz = 21674.0
    k = jnp.linspace(-0.5, 0.0, 7)
    eager = mf60.fx0(k, fz)
    np.testing.assert_allclose(eqx.filter_jit(mf60.fx0)(k, fz), eager, rtol=1e-14)
    jitted = jax.jit(lambda m, kappa: m.fx(kappa, 0.05, fz))  # the model as a pytree argument
    np.testing.assert_allclose(jitted(mf60, k), mf60.fx(k, 0.05, fz), rtol=1e-14)
    np.testing.assert_allclose(jax.vmap(mf60.fx0, in_axes=(0, None))(k, fz), eager, rtol=1e-14)
    # dFx0/dkappa at kappa = 0 (the bound KPUMAX) is the slip stiffness Kx = PKX1 Fz (dfz = 0),
    # the one-sided slope from inside; dFy0/dalpha at alpha* = -SHy is Ky.
    dfx = jax.grad(mf60.fx0)(0.0, fz)
    assert float(dfx) == pytest.approx(7.5991 * fz, rel=1e-9)
    ky = -12.265 * fz * math.sin(2 * math.atan(1 / 2.3291))
    alpha0 = -math.atan(4.1814e-3)
    assert float(jax.grad(mf60.fy0)(alpha0, fz)) * math.cos(alpha0) ** 2 == pytest.approx(
        ky, rel=1e-9
    )
    for f in (mf60.fx, mf60.fy):
        g = jax.grad(f, argnums=(0, 1, 2, 3))(0.0, 0.0, fz, 0.0)
        assert np.all(np.isfinite(g))
    active = _with(mf60, **ACTIVE)
    grads = eqx.filter_grad(lambda m: m.fx(0.0, 0.0, fz) + m.fy(0.0, 0.0, fz))(active)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(grads))
    assert float(grads.PVX1) == pytest.approx(fz, rel=1e-12)  # SVx = Fz PVX1 at dfz = 0
    # vmap over stacked coefficients (e.g. two friction levels).
    models = [_with(mf60, PDX1=mu) for mu in (0.9, 0.5)]
    stacked = jax.tree.map(lambda *xs: np.stack(xs), *models)
    fx = jax.vmap(lambda m: m.fx0(-0.3, fz))(stacked)
    np.testing.assert_allclose(fx, [float(m.fx0(-0.3, fz)) for m in models], rtol=1e-14)


def test_ranges_clip_and_report(mf60):
    fz = 21674.0
    assert float(mf60.fx0(-1.5, fz)) == float(mf60.fx0(-0.8, fz))
    assert float(mf60.fx0(0.2, fz)) == float(mf60.fx0(0.0, fz))  # driving side: outside range
    assert float(mf60.fx0(-0.1, 50000.0)) == float(mf60.fx0(-0.1, 30578.0))
    assert float(mf60.fy0(0.5, fz)) == float(mf60.fy0(0.19769, fz))
    assert float(mf60.fy0(0.05, fz, 0.4)) == float(mf60.fy0(0.05, fz, 0.1225))
    assert float(jax.grad(mf60.fx0)(-1.5, fz)) == 0.0
    # mu_x keeps the friction of the nearest valid load.
    assert float(mf60.mu_x(-0.1, 50000.0)) == float(mf60.mu_x(-0.1, 30578.0))
    unclipped = MagicFormula52.from_tir(
        builtin_tir("335_65R22_5_G275MSA_60psi"), clip_to_range=False
    )
    assert float(unclipped.fx0(0.05, fz)) > 0.0 > float(unclipped.fx0(-0.05, fz))
    assert float(unclipped.fx0(-0.1, 50000.0)) != float(mf60.fx0(-0.1, 50000.0))
    inside = mf60.in_range(kappa=np.array([-0.9, -0.8, -0.1, 0.0, 0.1]), fz=40000.0)
    assert inside["kappa"].tolist() == [False, True, True, True, False]
    assert not bool(inside["fz"]) and set(inside) == {"kappa", "fz"}
    assert bool(jax.jit(lambda a: mf60.in_range(alpha=a)["alpha"])(0.1))
    mf60.check_range(kappa=-0.1, alpha=0.1, gamma=0.0, fz=fz)
    with pytest.raises(ValueError, match=r"kappa outside \[-0.8, 0\] at 1 point.*fz outside"):
        mf60.check_range(kappa=[-0.1, 0.3], fz=5000.0)


def test_exact_angles_option():
    path = builtin_tir("335_65R22_5_G275MSA_60psi")
    exact = MagicFormula52.from_tir(path)
    plain = MagicFormula52.from_tir(path, exact_angles=False)
    c = dict(C60)
    alpha, fz, gamma = 0.15, 20000.0, 0.05
    assert float(exact.fy0(alpha, fz, gamma)) != float(plain.fy0(alpha, fz, gamma))
    # With the plain angles, alpha* = alpha and gamma* = gamma: the hand formula at the
    # angles whose tan / sin are alpha and gamma.
    want = hand_fy0(c, math.atan(alpha), fz, math.asin(gamma))[0]
    assert rel(plain.fy0(alpha, fz, gamma), want) < 1e-9


def test_no_global_x64_needed():
    # The entry points compute in float64 even when called under float32 mode.
    mf = MagicFormula52.from_tir(builtin_tir("335_65R22_5_G275MSA_40psi"))
    with jax.enable_x64(False):
        out = mf.fx0(-0.1, 16929.0)
    assert out.dtype == jnp.float64
    assert os.path.basename(builtin_tir("335_65R22_5_G275MSA_40psi.tir")).endswith("40psi.tir")


# --------------------------------------------------------------------------- low loads
#
# Below FZMIN the forces are those at FZMIN scaled by Fz / FZMIN (zero at Fz = 0), above
# FZMAX those at FZMAX (jaxslip.tires.tir module docstring). The reference here is a NumPy
# evaluation of the published pure-slip equations, with the coefficients read from the file
# and the scale factors applied as in Pacejka (2006), (4.E1)-(4.E28), at gamma = 0.

SCALED = dict(LFZO=1.15, LCX=0.95, LMUX=0.9, LEX=1.1, LKX=0.85, LHX=1.3, LVX=0.7)
SCALED_Y = dict(LCY=1.05, LMUY=0.92, LEY=0.9, LKY=1.1, LHY=0.8, LVY=1.2)
SHIFTS = dict(PHX1=0.002, PHX2=-0.001, PVX1=0.01, PVX2=-0.004, PEX4=0.3)  # so LHX, LVX act
_SCALE_NAMES = ("LFZO", "LCX", "LMUX", "LEX", "LKX", "LHX", "LVX")
_SCALE_NAMES_Y = ("LCY", "LMUY", "LEY", "LKY", "LHY", "LVY")


def np_fx0(c, kappa, fz):
    """Fx0 of MF 5.2, (4.E9)-(4.E18), gamma = 0, scale factors included; NumPy."""
    kappa, fz = np.broadcast_arrays(np.asarray(kappa, float), np.asarray(fz, float))
    Fz0 = c["FNOMIN"] * c["LFZO"]  # (4.E1)
    dfz = (fz - Fz0) / Fz0  # (4.E2)
    kx = kappa + (c["PHX1"] + c["PHX2"] * dfz) * c["LHX"]  # (4.E10), (4.E17)
    Cx = c["PCX1"] * c["LCX"]
    Dx = (c["PDX1"] + c["PDX2"] * dfz) * c["LMUX"] * fz
    Ex = (c["PEX1"] + c["PEX2"] * dfz + c["PEX3"] * dfz**2) * (1 - c["PEX4"] * np.sign(kx))
    Ex = np.minimum(Ex * c["LEX"], 1.0)
    Kx = fz * (c["PKX1"] + c["PKX2"] * dfz) * np.exp(c["PKX3"] * dfz) * c["LKX"]
    Bx = Kx / (Cx * Dx + EPS)  # Dx >= 0 with these files
    SVx = fz * (c["PVX1"] + c["PVX2"] * dfz) * c["LVX"] * c["LMUX"]
    u = Bx * kx
    return Dx * np.sin(Cx * np.arctan(u - Ex * (u - np.arctan(u)))) + SVx


def np_fy0(c, alpha, fz):
    """Fy0 of MF 5.2, (4.E19)-(4.E28), gamma = 0, scale factors included; NumPy."""
    alpha, fz = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(fz, float))
    Fz0 = c["FNOMIN"] * c["LFZO"]
    dfz = (fz - Fz0) / Fz0
    ay = np.tan(alpha) + (c["PHY1"] + c["PHY2"] * dfz) * c["LHY"]
    Cy = c["PCY1"] * c["LCY"]
    Dy = (c["PDY1"] + c["PDY2"] * dfz) * c["LMUY"] * fz
    Ey = np.minimum((c["PEY1"] + c["PEY2"] * dfz) * (1 - c["PEY3"] * np.sign(ay)) * c["LEY"], 1.0)
    Ky = c["PKY1"] * Fz0 * np.sin(2 * np.arctan(fz / (c["PKY2"] * Fz0))) * c["LKY"]
    CD = Cy * Dy
    By = Ky / (CD + np.where(CD < 0, -EPS, EPS))
    SVy = fz * (c["PVY1"] + c["PVY2"] * dfz) * c["LVY"] * c["LMUY"]
    u = By * ay
    return Dy * np.sin(Cy * np.arctan(u - Ey * (u - np.arctan(u)))) + SVy


def np_load_rule(c, force, x, fz):
    """``force(c, x, Fz)`` under the load rule: Fz clipped to FZMAX; below FZMIN the value at
    FZMIN times Fz / FZMIN; 0 at Fz <= 0."""
    x, fz = np.broadcast_arrays(np.asarray(x, float), np.asarray(fz, float))
    lo, hi = c["FZMIN"], c["FZMAX"]
    w = np.where(fz <= 0, 0.0, np.where(fz < lo, fz / lo, 1.0))
    return w * force(c, x, np.clip(fz, lo, hi))


def _coefficients(name, **override):
    tir = read_tir(builtin_tir(name))
    names = {k for k in tir.keys() if isinstance(tir[k], int | float)}
    c = {k: float(tir[k]) for k in names}
    for k in _SCALE_NAMES + _SCALE_NAMES_Y:
        c.setdefault(k, 1.0)
    c.update(override)
    return c


def _low_loads(c):
    """0, 1 N, FZMIN / 2, FZMIN, FZMAX, 1.2 FZMAX, then 0 ... FZMIN in 200 steps."""
    lo, hi = c["FZMIN"], c["FZMAX"]
    return np.concatenate([[0.0, 1.0, 0.5 * lo, lo, hi, 1.2 * hi], np.linspace(0.0, lo, 201)])


LOW_KAPPA = np.array([-0.8, -0.5, -0.15, -0.03, 0.0])[:, None]
LOW_ALPHA = np.array([-0.15, -0.05, 0.02, 0.1])[:, None]


@eqx.filter_jit
def _low_load_forces(m, fz):
    # One compiled program per static configuration: eager calls would compile each
    # primitive for each new shape.
    return (
        m.fx0(LOW_KAPPA, fz),
        m.fy0(LOW_ALPHA, fz),
        m.fx(-0.15, 0.1, fz),
        m.fy(-0.15, 0.1, fz),
        m.mu_x(-0.15, fz),
    )


@pytest.mark.parametrize("name", ["335_65R22_5_G275MSA_60psi", "335_65R22_5_G275MSA_95psi"])
@pytest.mark.parametrize("scaled", [False, True], ids=["file", "scaled"])
def test_load_rule_against_numpy(name, scaled):
    over = {**SCALED, **SCALED_Y, **SHIFTS} if scaled else {}
    c = _coefficients(name, **over)
    mf = MagicFormula52.from_tir(builtin_tir(name))
    mf = _with(mf, **over) if over else mf
    fz = _low_loads(c)
    lo = c["FZMIN"]
    fx0, fy0, fx, fy, mu_x = (np.asarray(x) for x in _low_load_forces(mf, fz))
    np.testing.assert_allclose(fx0, np_load_rule(c, np_fx0, LOW_KAPPA, fz), rtol=1e-9, atol=0)
    np.testing.assert_allclose(fy0, np_load_rule(c, np_fy0, LOW_ALPHA, fz), rtol=1e-9, atol=0)
    # A lifting wheel loses its force: exactly zero at Fz = 0, |F| ~ Fz below FZMIN ...
    assert np.all(fx0[:, 0] == 0.0) and np.all(fy0[:, 0] == 0.0)
    assert np.all(np.abs(fx0[:-1, 1]) < 1e-3 * np.abs(fx0[:-1, 3]))  # 1 N against FZMIN
    # ... and |F| does not decrease from 0 to FZMIN at fixed slip.
    grid = slice(6, None)
    for f in (fx0, fy0):
        mag = np.abs(f[:, grid])
        assert np.all(mag[:, 0] == 0.0) and np.all(np.diff(mag, axis=1) >= 0.0)
    # Continuous at FZMIN; mu_x = Fx0 / Fz below it (the friction at FZMIN).
    near = np.asarray(_low_load_forces(mf, np.full(fz.shape, lo * (1 - 1e-12)))[0])
    np.testing.assert_allclose(near[:, 0], fx0[:, 3], rtol=1e-11)
    np.testing.assert_allclose(mu_x[1:4], fx0[2, 1:4] / fz[1:4], rtol=1e-12)
    assert mu_x[0] == 0.0
    # The combined-slip forces follow the same rule (their G factors are taken at FZMIN).
    w = fz[:3] / lo
    np.testing.assert_allclose(fx[:3], w * fx[3], rtol=1e-12, atol=0)
    np.testing.assert_allclose(fy[:3], w * fy[3], rtol=1e-12, atol=0)
    assert fx[0] == 0.0 and fy[0] == 0.0 and fx[5] == fx[4] and fy[5] == fy[4]
    # Without clipping the equations are evaluated at the actual load, down to Fz = 0.
    free = MagicFormula52.from_tir(builtin_tir(name), clip_to_range=False)
    free = _with(free, **over) if over else free
    fx0_free = np.asarray(_low_load_forces(free, fz)[0])
    np.testing.assert_allclose(fx0_free[:, 1:4], np_fx0(c, LOW_KAPPA, fz[1:4]), rtol=1e-9)
    assert np.all(fx0_free[:, 0] == 0.0)


def test_load_rule_gradients(mf60):
    # Eager scalar calls: they share their compiled primitives with the tests above.
    lo = float(mf60.FZMIN)
    fs = (
        lambda m, z: m.fx0(-0.15, z),
        lambda m, z: m.fy0(0.1, z),
        lambda m, z: m.fx(-0.15, 0.1, z),
        lambda m, z: m.fy(-0.15, 0.1, z),
        lambda m, z: m.mu_x(-0.15, z),
    )
    slope = float(mf60.fx0(-0.15, lo)) / lo
    with jax.debug_nans(True):
        for z in (0.0, 1.0, -5.0):
            d_fz = [float(jax.grad(f, argnums=1)(mf60, z)) for f in fs]
            assert np.all(np.isfinite(d_fz))
            if z == 1.0:  # below FZMIN: the slope F(FZMIN) / FZMIN; mu_x is flat there
                assert d_fz[0] == pytest.approx(slope, rel=1e-12) and d_fz[4] == 0.0
            else:  # off the ground nothing moves
                assert d_fz == [0.0] * 5

        # and in the coefficients, FZMIN included (fx and fy contain fx0 and fy0)
        def both(m, z):
            return m.fx(-0.15, 0.1, z) + m.fy(-0.15, 0.1, z)

        for z in (0.0, 1.0):
            d_m = eqx.filter_grad(both)(mf60, z)
            leaves = jax.tree.leaves(d_m)
            assert all(np.isfinite(x) for x in leaves)
            assert z > 0 or all(x == 0.0 for x in leaves)
            if z == 1.0:
                assert float(d_m.FZMIN) != 0.0


def test_a_tir_fit_as_data_tables_and_figures():
    # The .tir fit's dataset, key figures and report (what the fit_tir kind writes): one
    # file at two loads (the second clipped to FZMAX), two curves.
    from jaxslip.identification.tire_fit import fit_tir

    stem = "335_65R22_5_G275MSA_60psi"
    res = fit_tir([stem], load_factors=[1.0, 1.5], curves=["piecewise_linear", "magic_formula"],
                  num_slips=21)  # fmt: skip
    ds = res.to_xarray()
    assert dict(ds.sizes) == {"case": 2, "curve": 2, "sample": 21}
    assert list(ds["curve"].values) == ["piecewise_linear", "magic_formula"]
    assert ds["load_N"].attrs["units"] == "N" and ds["mu_fit"].attrs["units"] == "1"
    assert ds["load_N"].values[0] == pytest.approx(21674.0)
    assert ds["load_N"].values[1] == pytest.approx(read_tir(builtin_tir(stem)).number("FZMAX"))
    assert ds["pressure_psi"].values.tolist() == [60.0, 60.0]
    case = res.cases[1]
    pwl = case.fits["piecewise_linear"]
    np.testing.assert_allclose(ds["mu"].values[1], case.mu)
    np.testing.assert_allclose(ds["mu_fit"].values[1, 0], np.asarray(pwl.fit.curve(case.slip)),
                               atol=1e-12)  # fmt: skip
    assert ds["rmse"].values[1, 0] == pwl.rmse and ds["mf_peak_mu"].values[1] == case.mf_peak_mu
    # at a fixed load the MF 5.2 Fx0 is a 4-parameter Magic Formula: fitted exactly
    assert ds["rmse"].values[:, 1].max() < 1e-8

    metrics, defs = res.metrics(), res.metric_definitions()
    assert list(metrics) == list(defs) and len(metrics) == 2 * 7
    mean = np.mean([c.fits["piecewise_linear"].rmse for c in res.cases])
    assert metrics["piecewise_linear.mean_rmse"] == pytest.approx(mean, rel=1e-12)
    assert metrics["magic_formula.n_not_successful"] == 0.0
    assert defs["piecewise_linear.max_rmse"] == (
        "max rmse of curve piecewise_linear over the 2 file x load cases (dimensionless)"
    )
    assert res.success and res.failures() == []
    report = res.markdown_report("tir_test", "two loads")
    assert report.startswith("# tir_test: traction curves fitted to .tir Magic Formula Fx0")
    assert "\n\ntwo loads\n\n" in report and "(21 points), at Fz = 1, 1.5 x FNOMIN" in report
    assert "60 psi: 21674, 30578 (1.5 FNOMIN -> FZMAX)" in report
    assert res.markdown_wide() in report and res.markdown_long() in report
    # a fit whose solver gave up: the result is not a success, and its line says which
    failed = dataclasses.replace(pwl.fit, result=optx.RESULTS.nonlinear_max_steps_reached)
    fits = {**case.fits, "piecewise_linear": dataclasses.replace(pwl, fit=failed)}
    worse = dataclasses.replace(res, cases=(res.cases[0], dataclasses.replace(case, fits=fits)))
    assert not worse.success
    (line,) = worse.failures()
    assert line.startswith("60 psi 30578 N piecewise_linear: nonlinear_max_steps_reached;")
    assert line in worse.issues()
