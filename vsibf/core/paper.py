"""The paper's published results (Wu, Qiu, Fu): the numbers we compare against.

Its simulation *parameters* (Table 1) are in :mod:`vsibf.core.parameters`; this module holds
its *results*: Table 2 (RMS/PV in nm, total time in min, for the three cases) and the
etch-rate optimum of fig. 11 (nm/s, RMSD in nm).  They are reference values typed from
the paper, never used as inputs of a computation.
"""

from __future__ import annotations

#: The paper's Table 2 (RMS/PV in nm, time in min).
PAPER_TABLE2 = {
    "case 1": {
        "layers": 2,
        "width_mm": 24.0,
        "crossed": True,
        "rms_whole_nm": 0.91,
        "pv_whole_nm": 11.47,
        "rms_centre_nm": 0.66,
        "pv_centre_nm": 4.91,
        "rms_margin_nm": 1.23,
        "pv_margin_nm": 11.42,
        "total_time_min": 220.6,
    },
    "case 2": {
        "layers": 4,
        "width_mm": 24.0,
        "crossed": False,
        "rms_whole_nm": 0.74,
        "pv_whole_nm": 9.17,
        "rms_centre_nm": 0.40,
        "pv_centre_nm": 2.78,
        "rms_margin_nm": 1.10,
        "pv_margin_nm": 9.17,
        "total_time_min": 221.0,
    },
    "case 3": {
        "layers": 2,
        "width_mm": 12.0,
        "crossed": False,
        "rms_whole_nm": 1.54,
        "pv_whole_nm": 19.04,
        "rms_centre_nm": 1.24,
        "pv_centre_nm": 7.44,
        "rms_margin_nm": 1.98,
        "pv_margin_nm": 19.04,
        "total_time_min": 791.2,
    },
}

#: The paper's etch-rate optimum (fig. 11), nm/s, and its RMSD, nm.
PAPER_ETCH_RATE_OPTIMUM = {"rate1_nm_s": 1.6, "rate2_nm_s": 1.3, "rmsd_nm": 0.9}

#: The paper's fig. 11 valley: "many lowlands around the line x + y = 2.9" (r1 + r2, nm/s).
PAPER_ETCH_RATE_VALLEY_NM_S = 2.9

__all__ = ["PAPER_ETCH_RATE_OPTIMUM", "PAPER_ETCH_RATE_VALLEY_NM_S", "PAPER_TABLE2"]
