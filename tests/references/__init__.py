"""Independent references the tests compare the harness against, one module per mechanism
(the built-in ones, and the test plugin's pendulum): derivations that share nothing with
the engine's general method (minimal coordinates, Kane's method in
``sympy.physics.mechanics``, a 50-digit solution)."""
