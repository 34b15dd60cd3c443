"""Output routes: how the thruster commands reach a vehicle's outputs (one module per route).

=================  =============================================  ==========================  =====================
route              message                                        vehicle-side timeout        plant personality
=================  =============================================  ==========================  =====================
``hil``            HIL_ACTUATOR_CONTROLS (normalised)             plant ESC timeout 0.2 s     ``px4-hil``
``ardusub-rc``     RC_CHANNELS_OVERRIDE → RCIN1..6 passthrough    FS_PILOT_TIMEOUT (≤ 3 s)    ``ardusub``
``ardusub-servo``  MAV_CMD_DO_SET_SERVO per output                none (values persist)       ``ardusub``
``ardusub-lua``    COMMAND_LONG USER_1 → thrusters.lua            NNT_TIMEOUT (300 ms)        ``ardusub``
``px4-actuator``   MAV_CMD_DO_SET_ACTUATOR (Actuator Set 1–6)     none (values persist)       ``px4``
``can``            DroneCAN esc.RawCommand on a CAN bus           ESC timeout 0.2 s           ``px4-hil`` + ``--can``
=================  =============================================  ==========================  =====================

Every route also flies the HIL plant in lockstep (a sync token ends each answer,
:mod:`autopilot.routes.base`), which is how CI tests them; real vehicles are realtime.

Each module's docstring lists the vehicle-side parameters; ``docs/first-dive.md``
says how to set them. :class:`DryRun` wraps any route and sends nothing.
"""
