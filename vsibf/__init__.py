"""vsibf: variable-spot ion beam figuring (Wu, Qiu, Fu), a reproducible compendium.

The subpackages follow the data flow; each imports only from those before it
(``tests/test_architecture.py`` keeps it so):

- :mod:`vsibf.core`: removal function, etching time (eq. 4) and its compiled Gaussian-sum
  kernels, trapezoid kinematics, machines, the paper's Table 1 and published numbers,
  validation, atomic outputs, tables;
- :mod:`vsibf.maps`: map grids (mm), clear apertures, metrics, random surfaces, readers;
- :mod:`vsibf.programming`: scan path programming (raster, layers, belts, superposition);
- :mod:`vsibf.line`: one line's diaphragm trajectory (S-curves, the line problem, solvers);
- :mod:`vsibf.prediction`: the prediction sum and etch-rate fine tuning;
- :mod:`vsibf.conventional`: conventional dwell-time IBF (1-D, 2-D, stage realisation);
- :mod:`vsibf.pipeline`: a case end to end, Table 2, line jobs, case files, process time;
- :mod:`vsibf.judge`: the ensemble, the claims ledger, the head-to-head;
- :mod:`vsibf.hardware`: the diaphragm motor (GRBL 1.1 driver, emulator, calibration);
- :mod:`vsibf.figures` and :mod:`vsibf.compendium` (runner, report, CLI) use all of these
  and are imported by none.

Units: mm, s, nm, nm/s, motor steps.
"""

__version__ = "0.1.0"
