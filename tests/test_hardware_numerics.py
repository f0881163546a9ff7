"""GRBL's float32 number handling (vsibf.hardware.numerics) against real C float arithmetic.

The C harness below is written for this test (it is not GRBL's code): it performs the
documented steps of GRBL 1.1's ``read_float`` (nuts_bolts.c), the planner's
``lround(target * steps_per_mm)`` (planner.c) and ``printFloat`` (print.c) with C's own
``float``/``double`` types and libm's ``lround``, compiled twice: with float constants (the
ATmega328p, where avr-gcc's double is a float) and with double constants (the same source
compiled for a PC).  The Python model must agree bit for bit on every string.
"""

import shutil
import subprocess

import numpy as np
import pytest

from vsibf.hardware.numerics import (
    lround,
    mpos_text,
    parse_number,
    print_float,
    read_float,
    step_text,
    steps_of_text,
    target_steps,
)

HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include <stdint.h>
#include <string.h>
#ifdef HOST_BUILD
#define K001 0.01
#define K01 0.1
#define K10 10.0
#else
#define K001 0.01f
#define K01 0.1f
#define K10 10.0f
#endif
/* Parse like GRBL: sign, up to 8 accumulated digits, power-of-ten scaling in float. */
static int parse(const char *s, float *out) {
  int neg = 0, exp10 = 0, nd = 0, point = 0;
  uint32_t acc = 0;
  if (*s == '-' || *s == '+') { neg = (*s == '-'); s++; }
  for (; *s; s++) {
    if (*s >= '0' && *s <= '9') {
      nd++;
      if (nd <= 8) { if (point) exp10--; acc = acc * 10u + (uint32_t)(*s - '0'); }
      else if (!point) exp10++;
    } else if (*s == '.' && !point) { point = 1; } else { break; }
  }
  if (!nd) return 0;
  float v = (float)acc;
  if (v != 0) {
    while (exp10 <= -2) { v *= K001; exp10 += 2; }
    if (exp10 < 0) { v *= K01; } else if (exp10 > 0) { do { v *= K10; } while (--exp10 > 0); }
  }
  *out = neg ? -v : v;
  return 1;
}
/* Print like GRBL: scale by 100 per decimal pair, 10 for an odd one, add 0.5, truncate. */
static void show(float n, int places, char *buf) {
  char tmp[16]; int i = 0, k = 0;
  if (n < 0) { buf[k++] = '-'; n = -n; }
  int d = places;
  while (d >= 2) { n *= 100; d -= 2; }
  if (d) { n *= 10; }
  n += 0.5;
  uint32_t a = (uint32_t)(long)n;
  while (a > 0) { tmp[i++] = (char)('0' + a % 10); a /= 10; }
  while (i < places) tmp[i++] = '0';
  if (i == places) tmp[i++] = '0';
  for (; i > 0; i--) { if (i == places) buf[k++] = '.'; buf[k++] = tmp[i - 1]; }
  buf[k] = 0;
}
int main(void) {
  char text[64]; float spm;
  while (scanf("%63s %f", text, &spm) == 2) {
    float v;
    if (!parse(text, &v)) { printf("none\n"); continue; }
    long steps = lround(v * spm);
    float mpos = (float)steps / spm;
    char out[32];
    show(mpos, 3, out);
    uint32_t bits; memcpy(&bits, &v, 4);
    printf("%08x %ld %s\n", bits, steps, out);
  }
  return 0;
}
"""


def _texts() -> list[tuple[str, float]]:
    rng = np.random.default_rng(11)
    cases = []
    # Every half step of 250 and 1000 steps/mm below 40 mm written with 3-4 decimals, and
    # random texts of 0-6 decimals (also beyond 8 digits, signs, bare points).
    for spm in (250.0, 1000.0, 80.0, 3200.0, 333.333):
        for k in rng.choice(int(40 * spm), 300, replace=False):
            cases.append((f"{(k + 0.5) / spm:.4f}".rstrip("0").rstrip("."), spm))
    for _ in range(1500):
        d = int(rng.integers(0, 7))
        x = float(rng.uniform(-40, 40))
        cases.append((f"{x:.{d}f}", float(rng.choice([250.0, 1000.0, 100.0, 3200.0]))))
    cases += [
        ("26.17", 250.0),
        ("0.002", 250.0),
        ("33.0035", 250.0),
        ("27.17", 250.0),
        ("123456789", 1.0),
        ("1.23456789", 1000.0),
        ("-0.0005", 1000.0),
        ("+5", 250.0),
        (".5", 250.0),
        ("5.", 250.0),
        ("0", 1000.0),
    ]
    return cases


def test_known_values_and_rounding_rule():
    # 26.17 mm at 250 steps/mm is exactly half-way between steps 6542 and 6543.
    assert steps_of_text("26.17", 250) == 6543  # lround: half a step away from zero
    assert round(26.17 * 250) == 6542  # Python's half-to-even would land one step short
    assert mpos_text(6543, 250) == "26.172"
    assert steps_of_text("33.0035", 250) == 8251 and steps_of_text("0.002", 250) == 1
    assert steps_of_text("0.002", 250, build="host") == 0  # 0.0019999999 in the PC build
    assert lround(-2.5) == -3 and lround(2.5) == 3 and lround(-0.4999999) == 0
    assert target_steps(np.float32(-26.17), 250) == -6543
    value, end = read_float("X1.5Y2", 1)
    assert value == np.float32(1.5) and end == 4
    assert read_float("X-Y", 1) == (None, 1)
    # beyond 8 digits: integer digits scale the value, decimal digits are dropped
    assert parse_number("123456789") == np.float32(123456780)
    assert parse_number("1.23456789") == np.float32(1.2345678)
    with pytest.raises(ValueError, match="text must be a number"):
        parse_number("1e3")
    assert print_float(np.float32(0.03), 3) == "0.030" and print_float(1000.4, 0) == "1000"
    assert print_float(-0.0004, 3) == "-0.000" and print_float(0.0, 3) == "0.000"


@pytest.mark.parametrize("spm", [250.0, 1000.0, 80.0, 3200.0, 1000 / 3])
def test_step_text_is_unambiguous(spm):
    for n in (0, 1, 2, 7, 6543, 9000, 10**4, -3):
        text = step_text(n, spm)
        assert abs(float(text) * spm - n) <= 0.25
        for build in ("avr", "host"):
            assert target_steps(parse_number(text, build=build), spm) == n


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")
@pytest.mark.parametrize("build", ["avr", "host"])
def test_python_model_matches_c_float_arithmetic(tmp_path, build):
    src = tmp_path / "harness.c"
    src.write_text(HARNESS)
    exe = tmp_path / "harness"
    flags = ["-DHOST_BUILD"] if build == "host" else []
    # -ffp-contract=off: no fused multiply-add, so every product is rounded like GRBL's
    subprocess.run(
        ["gcc", "-O0", "-ffp-contract=off", *flags, str(src), "-o", str(exe), "-lm"],
        check=True,
        capture_output=True,
    )
    cases = _texts()
    stdin = "".join(f"{t} {spm!r}\n" for t, spm in cases)
    out = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True, check=True)
    rows = out.stdout.splitlines()
    assert len(rows) == len(cases)
    mismatches = []
    for (text, spm), row in zip(cases, rows):
        bits, steps, shown = row.split()
        value = parse_number(text, build=build)
        mine = (
            f"{value.view(np.uint32):08x}",
            target_steps(value, spm),
            mpos_text(target_steps(value, spm), spm),
        )
        if mine != (bits, int(steps), shown):
            mismatches.append((text, spm, mine, row))
    assert not mismatches, mismatches[:5]
