"""The Meshcat viewer: a run (or several) in 3D, live in the browser or as one offline HTML file.

The scene (:mod:`~qbss_pin.viewer.scene`), the live viewer
(:mod:`~qbss_pin.viewer.cell_viewer`) and its local server (:mod:`~qbss_pin.viewer.server`,
which runs :mod:`~qbss_pin.viewer.launcher` as a child process, on loopback unless told
otherwise), and the self-contained HTML file (:mod:`~qbss_pin.viewer.html`).

May import: foundation, approximation, model, plant, control, simulation.
"""
