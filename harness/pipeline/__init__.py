"""The pieces every study of a sweep shares, public and typed: the layer between the
core (plant, runs, control, comparison, scheduler) and the studies.

* :mod:`.config`: :class:`~.config.SweepConfig`, the sweep's configuration and its rules;
* :mod:`.cases`: the cases and where they start (:func:`~.cases.prepare`);
* :mod:`.levels`: MuJoCo's timestep levels and a reduced model's steps on a batch;
* :mod:`.steps`: how a reduced model's steps are chosen per case from its own error;
* :mod:`.outcomes`: how each case ends, and a closed loop's performance;
* :mod:`.verdicts`: a pair of models compared, the exit-code gate, the cases kept;
* :mod:`.warmup`: the reduced models' kernels compiled before a pool runs them;
* :mod:`.store`: where runs go, and the latest study of the same settings.
"""
