"""The engine: the one loop that claims, executes and stores the tasks of every kind
(``loop.py``), where they execute (``executors.py``, ``dask_cluster.py``) and the results
store (``store.py``, ``codec.py``, ``keys.py``)."""
