"""Flux-tower (eddy-covariance) data: fetch, read, validate, clean, partition, targets, split.

One module per step; the DVC stage scripts in ``pipelines/`` and the ``pernn flux`` command both
call the file-level functions in :mod:`pernn.flux.stages`. Column names and units live in
:mod:`pernn.schema`; see ``docs/flux.md`` for the table contract.
"""
