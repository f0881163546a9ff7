"""Simulation parameters of the paper (Table 1) as the objects the code uses.

``TABLE1`` is the single source of the paper's numbers: the notebooks build their
limits and defaults from it, and the Table 1 notebook writes it out (it is not a typed
copy of the paper's table).
"""

from __future__ import annotations

from dataclasses import dataclass

from .motion import MachineLimits


@dataclass(frozen=True)
class SimulationParameters:
    """Paper Table 1 (1-D trajectory-optimisation demo).

    Attributes
    ----------
    v_scan_mm_s : float
        Beam scanning velocity, mm/s.
    limits : MachineLimits
        Motor limits ``v_u`` (steps/s), ``a_u`` (steps/s^2), gear ratio ``k`` (mm/step),
        aperture range (mm, ``phi0`` = largest).
    r : float
        Empirical factor of eq. 6.
    n_iter_max : int
        Pattern-search iteration limit.
    r_etch_max_nm_s : float
        Maximum etch rate, nm/s.
    """

    v_scan_mm_s: float = 1.10
    limits: MachineLimits = MachineLimits()
    r: float = 0.9
    n_iter_max: int = 240
    r_etch_max_nm_s: float = 1.0

    @property
    def phi0_mm(self) -> float:
        """Largest aperture ``phi0``, mm."""
        return self.limits.phi_max_mm

    def rows(self) -> list[dict]:
        """Table 1 as rows ``symbol, description, value, unit`` (paper order)."""
        lim = self.limits
        return [
            {
                "symbol": "v_scan",
                "description": "beam scanning velocity",
                "value": self.v_scan_mm_s,
                "unit": "mm/s",
            },
            {
                "symbol": "k",
                "description": "gear ratio",
                "value": lim.mm_per_step,
                "unit": "mm/step",
            },
            {
                "symbol": "v_u",
                "description": "upper velocity limit",
                "value": lim.v_max_steps_s,
                "unit": "steps/s",
            },
            {
                "symbol": "a_u",
                "description": "upper acceleration limit",
                "value": lim.a_max_steps_s2,
                "unit": "steps/s^2",
            },
            {
                "symbol": "Phi_0",
                "description": "limit of aperture diameter",
                "value": lim.phi_max_mm,
                "unit": "mm",
            },
            {
                "symbol": "r",
                "description": "empirical factor of eq. 6",
                "value": self.r,
                "unit": "1",
            },
            {
                "symbol": "N_iter,max",
                "description": "maximum number of iterations",
                "value": self.n_iter_max,
                "unit": "1",
            },
            {
                "symbol": "r_etch,max",
                "description": "maximum etch rate",
                "value": self.r_etch_max_nm_s,
                "unit": "nm/s",
            },
            {
                "symbol": "Phi_min",
                "description": "smallest aperture (our choice; not in the paper)",
                "value": lim.phi_min_mm,
                "unit": "mm",
            },
        ]


#: The paper's Table 1.
TABLE1 = SimulationParameters()

#: Side of the paper's simulated part, mm (a 300 x 300 mm square, sec. 5; Table 2's maps and
#: fig. 5's line).  A default for the paper's figures only: a part of your own brings its
#: own extent (every length of a case derives from the map, the machine and the case).
PAPER_PART_MM = 300.0
#: Side of the paper's centre square ("centering area"), mm: 240 of the 300 mm part
#: (Table 2).  Its proportion to the part sets the centre of any map given no region
#: (:func:`vsibf.maps.metrics.default_region`).
PAPER_CENTRE_MM = 240.0
