"""The composition root of the Lineup server: the one package above all the others.

The layering (docs/architecture.md, checked by tests/test_import_graph.py) is
``lineup <- jobs <- {service, worker} <- lineup_server``: the library names no server
package, the shared core neither the API nor the worker, and the API and the worker
never each other. What needs several of them at once lives here:

``cli``       the ``lineup`` console script: the library's commands plus ``api``,
              ``worker`` and ``serve`` (each package imported only when its command runs)
``serve``     ``lineup serve``: API + private Redis + workers in one process tree
``embedded``  the private ``redis-server`` and worker subprocesses of ``lineup serve``
              (and of the tests and benchmarks that need a real stack)
``demo``      the README demo client (``lineup serve --demo``), over ``lineup_client``
"""
