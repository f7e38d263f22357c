"""Many takes at once (issue #18): ``mocap batch MANIFEST`` on Ray.

- :mod:`pipeline.batch.manifest`: ``batch.toml`` read and validated before any work.
- :mod:`pipeline.batch.node`: per-task threads, the node-local numba cache and warm-up, locks.
- :mod:`pipeline.batch.tasks`: the work of one task (init a performer, track a take, evaluate it).
- :mod:`pipeline.batch.graph`: the Ray graph, the embedded runtime or a cluster, progress, Ctrl-C.
- :mod:`pipeline.batch.report`: ``batch_report.json`` and the summary table.

Ray is an optional dependency (``pip install mocap-pipeline[batch]``), imported only inside
:mod:`pipeline.batch.graph`'s functions; the manifest can be checked without it.
"""
