"""Campaigns: many offline runs of one scenario over axes (``autopilot campaign SPEC.toml``, docs/campaigns.md).

* :mod:`~autopilot.campaign.spec`: the spec (TOML or dict) validated into a :class:`CampaignSpec`, expanded
  into keyed cases (a grid or a seeded Monte-Carlo);
* :mod:`~autopilot.campaign.axes`: what each axis changes (the scenario, or the plant's vehicle only);
* :mod:`~autopilot.campaign.case`: one case → one offline run (:func:`autopilot.sim.offline.simulate`) → one row;
* :mod:`~autopilot.campaign.backends`: serially, on a pool of local processes, or on Ray;
* :mod:`~autopilot.campaign.results`: rows appended as they finish, read back to resume;
* :mod:`~autopilot.campaign.run`: :func:`run_campaign`;
* :mod:`~autopilot.campaign.report`, :mod:`~autopilot.campaign.figures`: success rates, percentiles, worst cases,
  box plots;
* :mod:`~autopilot.campaign.cli`: the command's options and output.

Nothing is re-exported here: import each name from its module.
"""
