"""The sweep of `cargo xtask sweep` in Python: the same grid syntax, the same runs through the
same .fmu (FMPy's FMU2Slave, the same FMI calls in the same order as the Rust importer), the
same metrics computed in the same order, the same metrics.csv; `dask_sweep.py` runs it on a
Dask cluster."""
