"""Sweeps and Monte Carlo studies: sweep files, runners (serial, local processes, Dask), the table.

May import: foundation, approximation, model, plant, control, simulation, viewer, studies.
"""
