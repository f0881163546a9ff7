"""Writers of small interferometer and MATLAB files for the reader tests (no fetched files).

* MetroPro ``.dat``: prysm 0.21.1 (the release on PyPI) reads ``.dat`` but has no
  writer, so the header fields that ``prysm.io.read_zygo_metadata`` reads are packed
  here at the format's offsets (big-endian), followed by the phase as big-endian int32
  counts ``h / (S * O * wavelength / R)`` with the invalid-phase sentinel.
* Mx ``.datx``: an HDF5 file laid out as the format describes (``Data/Surface/{GUID}``
  with ``Unit``, ``Wavelength``, ``Interferometric Scale Factor``, ``Obliquity Factor``,
  ``No Data``, ``X/Y/Z Converter`` compound attributes and a ``MetaData`` link table).
* MATLAB v7.3: an HDF5 file with a 512-byte user block holding the MATLAB header text,
  every array stored transposed (MATLAB is column-major) with a ``MATLAB_class``.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

METROPRO_INVALID = 2147483640
PHASE_RES = {0: 4096, 1: 32768, 2: 131072}
GUID = "{6A2C37B8-2F4E-4C4B-9E39-5D7A0C1E0001}"


def write_metropro_dat(
    path: str | Path,
    heights_nm: np.ndarray,
    pixel_m: float,
    *,
    wavelength_m: float = 632.8e-9,
    scale_factor: float = 0.5,
    obliquity: float = 1.0,
    phase_res: int = 1,
    magic: int = 0x881B036F,
) -> np.ndarray:
    """Write ``heights_nm[row, col]`` (image rows top-down, NaN = invalid); return the counts."""
    h = np.asarray(heights_nm, dtype=float)
    ny, nx = h.shape
    header = bytearray(834)
    struct.pack_into(">I", header, 0, magic)
    struct.pack_into(">H", header, 4, 1)  # header format
    struct.pack_into(">I", header, 6, 834)  # header size
    struct.pack_into(">HHHH", header, 64, 0, 0, nx, ny)  # phase origin and size
    struct.pack_into(">I", header, 72, 4 * nx * ny)  # phase bytes
    struct.pack_into(">f", header, 164, scale_factor)
    struct.pack_into(">f", header, 168, wavelength_m)
    struct.pack_into(">f", header, 176, obliquity)
    struct.pack_into(">f", header, 184, pixel_m)
    struct.pack_into(">H", header, 218, phase_res)
    # The reader uses the float32 values of the header: quantise with them.
    s, w, o = (np.float32(v) for v in (scale_factor, wavelength_m, obliquity))
    step_nm = float(s) * float(o) * float(w) / PHASE_RES[phase_res] * 1e9
    counts = np.where(np.isfinite(h), np.rint(np.nan_to_num(h) / step_nm), METROPRO_INVALID)
    counts = counts.astype(">i4")
    Path(path).write_bytes(bytes(header) + counts.tobytes())
    return counts


def write_datx(
    path: str | Path,
    surface: np.ndarray,
    pitch_m: tuple[float, float],
    *,
    unit: str = "Fringes",
    wavelength_m: float = 632.8e-9,
    scale_factor: float = 0.5,
    obliquity: float = 1.0,
    no_data: float = 1.7976931348623157e308,
    flat: bool = False,
) -> None:
    """A ``.datx``-like HDF5 file holding ``surface[row, col]`` (rows top-down) in ``unit``."""
    import h5py

    sdt = h5py.string_dtype()
    conv_dt = np.dtype(
        [
            ("Category", sdt),
            ("BaseUnit", sdt),
            ("HDFUnit", sdt),
            ("Parameters", h5py.vlen_dtype(np.float64)),
        ]
    )

    def converter(cat, base, hdf, params):
        c = np.empty(1, dtype=conv_dt)
        c[0] = (cat, base, hdf, np.asarray(params, dtype=np.float64))
        return c

    with h5py.File(path, "w") as f:
        meta = np.array(
            [("Root", "Measurement", "{M}"), ("{M}", "Surface", GUID)],
            dtype=[("Source", sdt), ("Link", sdt), ("Destination", sdt)],
        )
        f.create_dataset("MetaData", data=meta)
        name = "Data/Surface" if flat else f"Data/Surface/{GUID}"
        ds = f.create_dataset(name, data=np.asarray(surface, dtype=np.float64))
        ds.attrs["Unit"] = np.array([unit.encode()])
        ds.attrs["Wavelength"] = np.array([wavelength_m])
        ds.attrs["Interferometric Scale Factor"] = np.array([scale_factor])
        ds.attrs["Obliquity Factor"] = np.array([obliquity])
        ds.attrs["No Data"] = np.array([no_data])
        ds.attrs["X Converter"] = converter("LateralCat", "Pixels", "Meters", [0, pitch_m[0], 0, 0])
        ds.attrs["Y Converter"] = converter("LateralCat", "Pixels", "Meters", [0, pitch_m[1], 0, 0])
        ds.attrs["Z Converter"] = converter(
            "HeightCat", unit, "Meters", [0, wavelength_m, scale_factor, obliquity]
        )


def write_mat73(path: str | Path, variables: dict[str, np.ndarray]) -> None:
    """A MATLAB v7.3 file (HDF5 with the MATLAB user block, arrays transposed)."""
    import h5py

    with h5py.File(path, "w", userblock_size=512) as f:
        for k, v in variables.items():
            d = f.create_dataset(k, data=np.asarray(v, dtype=np.float64).T)
            d.attrs["MATLAB_class"] = np.bytes_("double")
    text = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: vsibf tests HDF5 schema 1.00 ."
    head = text.ljust(116, b" ") + b" " * 8 + struct.pack("<H", 0x0200) + b"IM"
    with open(path, "r+b") as fh:
        fh.write(head)
