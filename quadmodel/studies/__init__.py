"""Chapters 14-16 and beyond: the studies that fly the simulator of
`quadmodel.simulation` - the flight-test campaign of Appendix A.4, the calibration
on Table 14.1, the held-out validation, the flight twin and its inconsistencies, the
landing Monte Carlo and its committed results, and the LQG study of ch. 16.3."""
