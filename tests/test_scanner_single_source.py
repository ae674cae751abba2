"""The scanner's pulse and coil-heat arithmetic lives in ``mrinav/nav/scanner.py`` only.

Every other module (environment, NMPC model and controller, baselines, benchmark) calls the
scanner's laws (:func:`mrinav.nav.scanner.limit_pulse` and its parts). This test greps the
package's source for the formulas' fingerprints: the trapezoid's ``T_p − 4 t_r / 3``, a
ramp ``|G| / S``, the slew-limited triangle ``S T_p / 2``, the heat weight ``min(1, TR/τ)``,
the budget's ``G_rms²``, the cooling ``exp(−t/τ)``, and arithmetic on a scanner's slew rate,
RMS limit or thermal time constant.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from mrinav.nav import scanner as sc

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("mrinav", "envs", "controllers", "experiments")
HOME = ROOT / "mrinav" / "nav" / "scanner.py"

_ATTR = r"\.(?:rms_gradient|thermal_time_constant|slew_rate)\b"
PATTERNS = {
    "trapezoid mean square (T_p - 4 t_r / 3)": r"-\s*4\.0\s*\*\s*\(?[\w.]+(?:\s*/\s*[\w.]+)?\)?\s*/\s*3\.0",
    "arithmetic on a scanner's slew rate, RMS limit or thermal time constant":
        r"(?:[-+*/]|\*\*)\s*(?:float\()?[\w.\[\]]*" + _ATTR + r"|" + _ATTR + r"\)?\s*(?:\*\*|[-+*/])",
    "ramp or triangle (|G| / S, S T_p / 2)":
        r"/\s*(?:\w+\.)?slew\b|\bslew\s*\*|\*\s*slew\b|/\s*\w+\[[\"']slew[\"']\]",
    "heat weight min(1, TR / tau)": r"min(?:imum)?\(1\.0,\s*[\w.\[\]]+\s*/\s*[\w.\[\]]*(?:tau\b|\[3\])",
    "G_rms squared": r"\bgrms\w*\s*\*\*\s*2|\bgrms\s*\*\s*grms\b",
    "cooling exp(-t / tau)": r"\bexp\(\s*-[^)]*/\s*\w*tau\b",
}


def _sources():
    for folder in FOLDERS:
        for f in sorted((ROOT / folder).rglob("*.py")):
            if f != HOME:
                yield f


def _code_lines(path: Path):
    """(line number, code) of a file's lines, comments and docstring-only lines skipped."""
    in_doc = False
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        stripped = line.strip()
        quotes = stripped.count('"""') + stripped.count("'''")
        if in_doc:
            if quotes % 2 == 1:
                in_doc = False
            continue
        if stripped.startswith(('"""', "'''")):
            in_doc = quotes % 2 == 1
            continue
        code = line.split("#", 1)[0]
        if code.strip():
            yield n, code


def find_scanner_arithmetic(paths) -> list[str]:
    """``path:line: what`` for every line of ``paths`` that matches a pattern."""
    hits = []
    for path in paths:
        for n, code in _code_lines(path):
            for what, pat in PATTERNS.items():
                if re.search(pat, code):
                    hits.append(f"{path.relative_to(ROOT)}:{n}: {what}: {code.strip()}")
    return hits


def test_no_pulse_or_heat_arithmetic_outside_the_scanner():
    hits = find_scanner_arithmetic(_sources())
    assert not hits, "pulse/heat arithmetic outside mrinav/nav/scanner.py:\n" + "\n".join(hits)


@pytest.mark.parametrize("line", [
    "        ms_sum += float(np.sum(peak**2 * (tp - 4.0 * ramp / 3.0))) / tr",
    "        e = e + (g * g * (tp - 4.0 * (g / slew) / 3.0) / tr - e) * k",
    "        ramp = np.abs(peak) / sc.slew_rate",
    "    g_slew = 0.5 * sc.slew_rate * tp",
    "        amp = min(1.0, 0.5 * scanner.slew_rate * tp / scanner.max_gradient)",
    "        tr = min(g / s.slew_rate, 0.5 * tp)",
    "    g_sus = min(scanner.max_gradient, scanner.rms_gradient / math.sqrt(d))",
    "        k_w = min(1.0, sp[4] / sp[3])",
    "    k = min(1.0, tr / tau)",
    "        self.grms2 = float(scenario.scanner.rms_gradient) ** 2",
    "        carry = rms_before[m] * math.exp(-opt.inter_bolus_s / tau)",
    "    ramp = ca.fabs(peak) / consts[\"slew\"]",
])
def test_the_grep_finds_the_formulas_it_looks_for(tmp_path, line):
    """Each formula as it was once written outside the scanner is caught (the check can fail)."""
    f = ROOT / "tests" / "_scanner_grep_probe.py"
    try:
        f.write_text(f"def probe():\n{line}\n", encoding="utf-8")
        assert find_scanner_arithmetic([f]), line
    finally:
        f.unlink(missing_ok=True)


def test_the_grep_skips_comments_and_docstrings():
    f = ROOT / "tests" / "_scanner_grep_probe.py"
    try:
        f.write_text('def probe():\n    """ramp = |G| / S: g / slew"""\n    x = 1  # g / slew\n', encoding="utf-8")
        assert find_scanner_arithmetic([f]) == []
    finally:
        f.unlink(missing_ok=True)


def test_the_laws_serve_numpy_numba_and_casadi_alike():
    """:func:`limit_pulse` on arrays (the reference), in the compiled kernel and on casadi
    symbols gives the same numbers (bitwise for NumPy and numba)."""
    from mrinav.symbolic import casadi_module

    ca = casadi_module()
    p = sc.SCANNERS["clinical"].params()
    rng = np.random.default_rng(3)
    a = rng.uniform(-1.3, 1.3, (50, 3))
    e = rng.uniform(0.0, 1.2, (50, 3)) * p.rms_gradient**2
    g_ref, r_ref, e_ref = sc.limit_pulse(a, e, p)
    for b in range(a.shape[0]):
        rms, peak, ramp = e[b].copy(), np.zeros(3), np.zeros(3)
        sc.gradient_pulses(a[b].copy(), p, rms, peak, ramp)
        assert np.array_equal(peak, g_ref[b]) and np.array_equal(ramp, r_ref[b]) and np.array_equal(rms, e_ref[b])
    xa, xe = ca.SX.sym("a", 3), ca.SX.sym("e", 3)
    g, r, e2 = sc.limit_pulse(xa, xe, p)
    f = ca.Function("f", [xa, xe], [ca.SX(g), ca.SX(r), ca.SX(e2)])
    for b in range(0, 50, 7):
        out = f(a[b], e[b])
        np.testing.assert_allclose(np.asarray(out[0]).ravel(), g_ref[b], rtol=1e-15, atol=0)
        np.testing.assert_allclose(np.asarray(out[2]).ravel(), e_ref[b], rtol=1e-14, atol=0)


def test_heat_caps_keep_the_limiter_from_derating():
    """Playing :func:`heat_caps` stage after stage, the limiter plays each cap unchanged
    (within round-off) and the heat average stays at or below G_rms²."""
    p = sc.scanner("clinical", rms_gradient=0.010, thermal_time_constant=30.0).params()
    e0 = np.full(2, 0.95 * p.rms_gradient**2)
    caps = sc.heat_caps(e0, p, 30, 1.0)
    e = e0.copy()
    for g in caps:
        peak, _, e = sc.limit_pulse(g / p.max_gradient, e, p)
        np.testing.assert_allclose(peak, g, rtol=1e-12)
        assert np.all(e <= p.rms_gradient**2 * (1 + 1e-12))
    assert not sc.heat_never_binds(e0, p, 30, 1.0)
    assert sc.heat_never_binds(np.zeros(2), p, 1, 0.1)
