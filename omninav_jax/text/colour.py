"""Perceptual colour distance: sRGB (D65) -> CIELAB and CIEDE2000 ΔE00.

Formulas: sRGB per IEC 61966-2-1 (linearisation and the RGB -> XYZ matrix), CIELAB with the D65 white
point (X_n, Y_n, Z_n) = (0.95047, 1, 1.08883), and CIEDE2000 as written out by G. Sharma, W. Wu and
E. N. Dalal, "The CIEDE2000 color-difference formula: implementation notes, supplementary test data,
and mathematical observations", Color Res. Appl. 30(1), 2005 (k_L = k_C = k_H = 1). jnp throughout, so
it runs inside kernels; inputs broadcast.

The lexicon's colour words get the sRGB values of the CSS Color Module Level 4 named colours of the same
name ("beige" #F5F5DC, "brown" #A52A2A, "grey" #808080, ...), so word-level colour constraints are
compared by ΔE00 between those swatches.

It lives in `text` (beside the lexicon whose colour words it measures) so that both the search factor
(`search.colour` re-exports it) and the simulated perception (`sim.perception`, colour confusions between
the world's rendered swatches) can use it; `text` imports no other package, hence `jnp.matmul` at
HIGHEST here rather than `xla.matmul`.
"""
from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from . import lexicon

_M = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
WHITE_D65 = np.array([0.95047, 1.0, 1.08883])

CSS_RGB = {"white": (255, 255, 255), "black": (0, 0, 0), "grey": (128, 128, 128), "red": (255, 0, 0),
           "orange": (255, 165, 0), "yellow": (255, 255, 0), "green": (0, 128, 0), "blue": (0, 0, 255),
           "purple": (128, 0, 128), "pink": (255, 192, 203), "brown": (165, 42, 42),
           "beige": (245, 245, 220)}


def srgb_to_lab(rgb):
    """sRGB in [0, 1] (..., 3) -> CIELAB (L*, a*, b*) under D65."""
    c = jnp.clip(jnp.asarray(rgb, jnp.float32), 0.0, 1.0)
    lin = jnp.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    xyz = jnp.matmul(lin, jnp.asarray(_M.T, jnp.float32), precision=jax.lax.Precision.HIGHEST)
    xyz = xyz / jnp.asarray(WHITE_D65, jnp.float32)
    d = 6.0 / 29.0
    f = jnp.where(xyz > d ** 3, jnp.cbrt(jnp.maximum(xyz, d ** 3)), xyz / (3 * d * d) + 4.0 / 29.0)
    return jnp.stack([116.0 * f[..., 1] - 16.0, 500.0 * (f[..., 0] - f[..., 1]),
                      200.0 * (f[..., 1] - f[..., 2])], -1)


def ciede2000(lab1, lab2):
    """ΔE00 between CIELAB colours (..., 3) (Sharma, Wu & Dalal 2005, Eqs. 1-22)."""
    lab1, lab2 = jnp.asarray(lab1, jnp.float32), jnp.asarray(lab2, jnp.float32)
    l1, a1, b1 = lab1[..., 0], lab1[..., 1], lab1[..., 2]
    l2, a2, b2 = lab2[..., 0], lab2[..., 1], lab2[..., 2]
    c7 = ((jnp.hypot(a1, b1) + jnp.hypot(a2, b2)) / 2.0) ** 7
    g = 0.5 * (1.0 - jnp.sqrt(c7 / (c7 + 25.0 ** 7)))
    a1p, a2p = (1.0 + g) * a1, (1.0 + g) * a2
    c1p, c2p = jnp.hypot(a1p, b1), jnp.hypot(a2p, b2)
    h1p = jnp.where((a1p == 0) & (b1 == 0), 0.0, jnp.degrees(jnp.arctan2(b1, a1p)) % 360.0)
    h2p = jnp.where((a2p == 0) & (b2 == 0), 0.0, jnp.degrees(jnp.arctan2(b2, a2p)) % 360.0)
    zero = c1p * c2p == 0
    dh = h2p - h1p
    dh = jnp.where(zero, 0.0, jnp.where(dh > 180.0, dh - 360.0, jnp.where(dh < -180.0, dh + 360.0, dh)))
    d_l, d_c = l2 - l1, c2p - c1p
    d_h = 2.0 * jnp.sqrt(c1p * c2p) * jnp.sin(jnp.radians(dh) / 2.0)
    lbar, cbar = (l1 + l2) / 2.0, (c1p + c2p) / 2.0
    hs = h1p + h2p
    hbar = jnp.where(zero, hs, jnp.where(jnp.abs(h1p - h2p) <= 180.0, hs / 2.0,
                                         jnp.where(hs < 360.0, (hs + 360.0) / 2.0, (hs - 360.0) / 2.0)))
    t = (1.0 - 0.17 * jnp.cos(jnp.radians(hbar - 30.0)) + 0.24 * jnp.cos(jnp.radians(2.0 * hbar))
         + 0.32 * jnp.cos(jnp.radians(3.0 * hbar + 6.0)) - 0.20 * jnp.cos(jnp.radians(4.0 * hbar - 63.0)))
    dtheta = 30.0 * jnp.exp(-(((hbar - 275.0) / 25.0) ** 2))
    rc = 2.0 * jnp.sqrt(cbar ** 7 / (cbar ** 7 + 25.0 ** 7))
    sl = 1.0 + 0.015 * (lbar - 50.0) ** 2 / jnp.sqrt(20.0 + (lbar - 50.0) ** 2)
    sc = 1.0 + 0.045 * cbar
    sh = 1.0 + 0.015 * cbar * t
    rt = -jnp.sin(jnp.radians(2.0 * dtheta)) * rc
    x, y, z = d_l / sl, d_c / sc, d_h / sh
    return jnp.sqrt(jnp.maximum(x * x + y * y + z * z + rt * y * z, 0.0))


def palette_lab() -> np.ndarray:
    """[num colours, 3] Lab of the lexicon's colour words, in lexicon.COLOURS order."""
    return _lab(palette_rgb())


def palette_rgb() -> np.ndarray:
    """[num colours, 3] sRGB in [0, 1] of the lexicon's colour words (CSS_RGB), in lexicon.COLOURS order."""
    return np.array([CSS_RGB[c] for c in lexicon.COLOURS], np.float32) / 255.0


def _lab(rgb) -> np.ndarray:
    with jax.ensure_compile_time_eval():        # a constant, also when first asked for inside a jit trace
        return np.asarray(srgb_to_lab(rgb))


def delta_e_eager(rgb) -> np.ndarray:
    """[C, C] ΔE00 between the sRGB colours `rgb` [C, 3] in [0, 1], computed now, op by op (eagerly, also
    inside a jit trace), on the default backend. Each op is compiled on its own the first time (126 small
    XLA compiles for the two tables; a first trace of the tiny pool took 18.0 s with them, 15.2 s
    without, on a 2-core CPU: BENCHMARKS.md): why `delta_e_table` ships its CPU tables. The
    last bits depend on how the ops were compiled (jit-fused as one program, or at another XLA CPU
    optimisation level, a pair moved by up to 1e-3), so a shipped table is these values for one backend
    and one XLA_FLAGS."""
    lab = _lab(rgb)
    with jax.ensure_compile_time_eval():
        return np.asarray(ciede2000(lab[:, None], lab[None, :]), np.float32)


TABLES = Path(__file__).with_name("delta_e_tables.npz")   # `python scripts/delta_e_tables.py` writes it
# The XLA_FLAGS settings the CPU tables are shipped for: none (a user's run) and the test suite's
# (tests/conftest.py); other settings and other backends compute theirs (`delta_e_eager`).
SHIPPED_FLAGS = ("", "--xla_backend_optimization_level=0")


def table_key(rgb, platform: str | None = None, xla_flags: str | None = None) -> str:
    """The name of the table for the colours `rgb` computed on `platform` (default: JAX's default backend)
    under `xla_flags` (default: the XLA_FLAGS environment variable): a digest of all three."""
    platform = jax.default_backend() if platform is None else platform
    flags = os.environ.get("XLA_FLAGS", "") if xla_flags is None else xla_flags
    what = np.ascontiguousarray(rgb, np.float32).tobytes() + repr((platform, sorted(flags.split()))).encode()
    return "de_" + hashlib.sha256(what).hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def _shipped() -> dict:
    if not TABLES.exists():
        return {}
    with np.load(TABLES) as z:
        return {k: z[k] for k in z.files}


def delta_e_table(rgb) -> np.ndarray:
    """[C, C] ΔE00 between the sRGB colours `rgb` [C, 3] in [0, 1] (symmetric, 0 on the diagonal): the
    table shipped for exactly these colours, this backend and these XLA_FLAGS when there is one
    (`delta_e_eager`'s values, written by `python scripts/delta_e_tables.py`), else `delta_e_eager` now.
    The same numbers either way on the CPU that wrote the file; the file saves a first trace its eager
    compiles."""
    rgb = np.asarray(rgb, np.float32)
    found = _shipped().get(table_key(rgb))
    return found.copy() if found is not None else delta_e_eager(rgb)


@functools.lru_cache(maxsize=1)
def palette_distance() -> np.ndarray:
    """[C, C] ΔE00 between the lexicon's colour words (symmetric, 0 on the diagonal)."""
    return delta_e_table(palette_rgb())


def write_tables(tables: dict, path: Path = TABLES):
    """Write {table_key: [C, C] table} to `path` whole (a temporary file renamed)."""
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, **tables)
    tmp.replace(path)
