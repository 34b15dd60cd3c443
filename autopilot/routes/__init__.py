"""Output routes: how the thruster commands reach a vehicle's outputs (one module per route).

=================  ====================================  =========  =============================  =====================
route              message                               thrusters  vehicle-side timeout           plant personality
=================  ====================================  =========  =============================  =====================
``hil``            HIL_ACTUATOR_CONTROLS (normalised)    16         plant ESC timeout 0.2 s        ``px4-hil``
``ardusub-rc``     RC_CHANNELS_OVERRIDE → RCIN1..6       6 [#rc]_   FS_PILOT_TIMEOUT (≤ 3 s)       ``ardusub``
``ardusub-servo``  MAV_CMD_DO_SET_SERVO per output       16         none (values persist)          ``ardusub``
``ardusub-lua``    COMMAND_LONG USER_2 → thrusters.lua   12         NNT_TIMEOUT (300 ms), neutral  ``ardusub``
``px4-actuator``   MAV_CMD_DO_SET_ACTUATOR (Set 1–6)     6 [#px4]_  none (values persist)          ``px4``
``can``            DroneCAN esc.RawCommand on CAN        20         ESC timeout 0.2 s              ``px4-hil`` + ``--can``
=================  ====================================  =========  =============================  =====================

.. [#rc] ArduSub's pilot-input failsafe neutralises RC 1–6 only; an override on RC 7+
   sticks for ever after a link loss (:mod:`autopilot.routes.ardusub_rc`).
.. [#px4] PX4 has six Actuator Set functions and ignores DO_SET_ACTUATOR's index ≠ 0
   (:mod:`autopilot.routes.px4_actuator`). A vehicle with more thrusters than its route
   drives is refused, naming the route to use.

Every route also flies the HIL plant in lockstep (a sync token ends each answer,
:mod:`autopilot.routes.base`), which is how CI tests them; real vehicles are realtime.

Each module's docstring lists the vehicle-side parameters; ``docs/first-dive.md``
says how to set them. :class:`DryRun` wraps any route and sends nothing.
"""
