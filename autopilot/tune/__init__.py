"""``autopilot tune``: gains for a vehicle (issue 15, item 3; docs/tuning.md).

A first design from the vehicle's model (:mod:`autopilot.tune.design`), the loops' margins that every candidate
must keep (:mod:`autopilot.tune.margins`, on :mod:`autopilot.core.stability`), a robust cost over a campaign
(:mod:`autopilot.tune.cost`, rows of :mod:`autopilot.campaign`), and a seeded search over the gains
(:mod:`autopilot.tune.search`, optuna: the ``tune`` extra, imported only there). What is tuned and what it is
judged on is a :class:`autopilot.tune.problem.TuneProblem`; the result is written by :mod:`autopilot.tune.output`.
"""
