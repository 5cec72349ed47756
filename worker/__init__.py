"""The Celery workers of Lineup: thin tasks over the library, nothing the API needs.

Modules (each with one job):

``celery_app``  the Celery app (configured by :func:`jobs.queue.celery_config`) and the
                worker signals: JSON logging, the liveness key, the built-in set at start
``tasks``       one thin task per job kind
``runner``      the runtime: claim, typed params, the kind's handler, the end of the
                record (problem details, redelivery cap); the registry of kinds
``context``     what a handler gets: the record, its typed params, the progress reporter
``kinds``       one module per job kind (``testing``: the test-only ``sleep``)
``cli``         ``lineup worker``

Everything the API shares with the workers (settings, job records, catalogue,
dispatch, queue naming, metrics, the embedded stack of ``lineup serve``) is in
:mod:`jobs`; this package imports it, and nothing outside imports this one (the API
sends tasks by name through :mod:`jobs.dispatch`).
"""
