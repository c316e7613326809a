"""FG-EQA in LeRobot: the EnvHub environment (``env.py``), its worker (``worker.py``), the
``--env.type=fgeqa`` config (``config``) and the offline hub cache (``hub_cache.py``)."""
