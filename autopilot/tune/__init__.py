"""``autopilot tune``: gains for a vehicle (issue 15, item 3; docs/tuning.md).

A first design from the vehicle's model (:mod:`autopilot.tune.design`), the loops' margins that every candidate
must keep (:mod:`autopilot.tune.margins`, on :mod:`autopilot.core.stability`), a robust cost over a campaign
(:mod:`autopilot.tune.cost`, rows of :mod:`autopilot.campaign`), and a seeded search over the gains
(:mod:`autopilot.tune.search`, optuna: the ``tune`` extra, imported only there). What is tuned and what it is
judged on is a :class:`autopilot.tune.run.TuneRequest`, made ready by :func:`autopilot.tune.run.prepare` (the
loops, :mod:`autopilot.tune.context`; the campaign, :mod:`autopilot.tune.evaluate`) and run by
:func:`autopilot.tune.run.run_tune`; the files are :mod:`autopilot.tune.output`'s.
"""
