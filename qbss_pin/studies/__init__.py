"""Studies: scenario files, the paper's Section 5 study, metrics, figures, report, stability.

The scenario (:mod:`~qbss_pin.studies.scenario`), building a run from it
(:mod:`~qbss_pin.studies.builders`), the check that the arms reach the path
(:mod:`~qbss_pin.studies.workspace_check`; for spatial cells
:mod:`~qbss_pin.studies.spatial_workspace_check`), the study (:mod:`~qbss_pin.studies.study`),
metrics, figures and the report, the stability tools and the approximator comparison.

May import: foundation, approximation, model, plant, control, simulation, viewer.
"""
