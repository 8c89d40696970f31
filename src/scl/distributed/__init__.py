"""Running the same work on local worker processes or on a Ray cluster (issue 23).

:mod:`scl.distributed.backends` runs a list of idempotent shards (deterministic indices, each
with its own seeds) on one of three executors and streams every finished shard back to the
driver; :mod:`scl.distributed.ddp` is the little ``torchrun`` / DistributedDataParallel glue of
``scl train``. Ray is optional (``pip install scl[ray]``) and imported only when asked for.
"""
