"""What the tests share that is neither a test nor an independent reference: the command
line run in-process or as a new process, the stand's reduced models in the paper's state
order. Importable as ``helpers`` (pytest's ``pythonpath`` puts tests/ on the path)."""
