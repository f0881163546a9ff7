"""vsibf: variable-spot ion beam figuring (Wu, Qiu, Fu), a reproducible compendium.

Data flow, one module per step: :mod:`vsibf.surface` (desired map) ->
:mod:`vsibf.programming` (scan path programming) -> :mod:`vsibf.lineproblem` (one line as
an optimisation problem) and :mod:`vsibf.trajectory` (its solution; kinematics in
:mod:`vsibf.motion`, the paper's search in :mod:`vsibf.patternsearch`) ->
:mod:`vsibf.linejobs` (lines on any executor) -> :mod:`vsibf.prediction`,
:mod:`vsibf.etching` / :mod:`vsibf.removal` (etching simulation) ->
:mod:`vsibf.figuring2d` (a case, Table 2), :mod:`vsibf.etchrate` ->
:mod:`vsibf.metrics`, :mod:`vsibf.tables`, :mod:`vsibf.casefiles` -> :mod:`vsibf.figures`.
The paper's own numbers: :mod:`vsibf.parameters` (Table 1), :mod:`vsibf.paper` (results).
Units: mm, s, nm, nm/s, motor steps.
"""

__version__ = "0.1.0"
