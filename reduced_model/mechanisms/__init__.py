"""The built-in mechanisms' statements for the engine, one module each: its T, Pi, F(q) = 0,
Q and actuators (a :class:`~reduced_model.constrained_system.ConstrainedSystem`), its
parameter dataclass and presets with their provenance, and whatever closed forms it
offers (assembly, equilibria). The harness's declaration of each lives in
``harness/mechanisms/<name>.py``, its MJCF in ``mjcf/<name>.xml``."""
