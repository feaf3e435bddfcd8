"""quadmodel: an executable workbook of the AAU 2009 X-3D-BL quadrotor report.

Modules follow the report's concepts: `parameters` (constants and their sources), `symbolic`
(ch. 3 and 6 in SymPy), `linear` (ch. 7 state-space model), `nonlinear` (ch. 3 + 5 plant),
`forces` (Appendix A thrust polynomial, induced inflow, battery discharge), `calibration`
(unpublished values recovered from printed ones), `scorecard` and `plotting`.
"""

__version__ = "0.1.0"
