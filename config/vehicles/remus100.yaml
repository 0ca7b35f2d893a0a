# REMUS 100 vertical-plane SITL vehicle. Coefficients: Prestero (2001), "Verification of a
# six-degree of freedom simulation model for the REMUS autonomous underwater vehicle",
# MIT/WHOI thesis, as tabulated in design §5. Units are in the key names; "per rad"
# is spelled "per_radian" (a key ending in _rad could be written _deg and would be converted
# the wrong way for a per-radian coefficient). Angles ending in _rad may be written _deg.
# Sign conventions: NED body frame, w and z down +, q and theta nose-up +, a positive stern
# plane gives a nose-down moment (m_uu_delta < 0). The equations: docs/sitl-model.md.

plant:
  # rigid body and hydrostatics, origin at the centre of buoyancy
  mass_kg: 30.48
  weight_n: 299.0
  buoyancy_n: 301.0            # Prestero measured 306 N; trimmed to +2 N net buoyant
  zg_m: 0.0196
  iyy_kg_m2: 3.45
  # added mass
  z_wdot_kg: -35.5
  z_qdot_kg_m_per_radian: -1.93
  m_wdot_kg_m: -1.93
  m_qdot_kg_m2_per_radian: -4.88
  # lift and fin terms
  z_uw_kg_per_m: -28.6
  z_uq_kg_per_radian: -5.22
  m_uw_kg: 24.0
  m_uq_kg_m_per_radian: -2.00
  z_uu_delta_kg_per_m_radian: -9.64
  m_uu_delta_kg_per_radian: -6.15
  # quadratic cross-flow drag
  z_ww_kg_per_m: -131.0
  m_ww_kg: 3.18
  m_qq_kg_m2_per_radian2: -188.0
  # speed loop, stern plane, integration
  speed_mps: 1.5
  speed_reference: water       # water: u through water = u0; ground: u0 - horizontal current
  fin_tau_s: 0.1
  fin_limit_deg: 20.0
  physics_hz: 200.0
  # initial state (a scenario's `initial:` overrides)
  initial_depth_m: 0.0
  initial_pitch_deg: 0.0
  initial_heave_mps: 0.0
  initial_pitch_rate_radps: 0.0

sensors:
  depth_noise_m: 0.02          # ArduSub SITL
  pitch_noise_deg: 0.1
  pitch_rate_noise_degps: 0.3
  depth_bias_m: 0.0
  pitch_bias_deg: 0.0
  pitch_rate_bias_degps: 0.0
  # Surface pressure at boot, reported as BARO1/BARO2_GND_PRESS (ArduSub calibrates it at
  # boot); deliberately not the standard 101325 Pa, so a service that assumes it is 7 cm off.
  surface_pa: 102000.0
  spec_grav: 1.0               # BARO_SPEC_GRAV (1.0 fresh water, ~1.024 sea water)

# MAVLink endpoint (sitl/config.py EndpointConfig): a simulated ArduSub flight controller.
# Defaults follow ArduSub and docs/contracts.md sections 3-4.
mavlink:
  sysid: 1
  compid: 1                    # MAV_COMP_ID_AUTOPILOT1
  gcs_sysid: 255               # SYSID_MYGCS: the only source of obeyed RC_CHANNELS_OVERRIDE
  gcs_compid: 190              # scenario depth targets come from 255/190
  service_sysid: 1             # ... addressed to the service 1/191
  service_compid: 191
  custom_mode: 19              # ArduSub MANUAL
  servo_number: 9              # AUX1: DO_SET_SERVO and SERVO_OUTPUT_RAW.servo9_raw
  servo_function: 0            # SERVO9_FUNCTION: 0 disabled = driven by DO_SET_SERVO only
  thruster_servo: 1            # SERVO1_FUNCTION = 33 (Motor1, the propeller)
  output_channel_offset: 0     # test knob: DO_SET_SERVO n drives output n + offset
  armed: true                  # HEARTBEAT armed flag (false: on the bench for fin-check)
  rc_channel: 9
  actuator_index: 1            # DO_SET_ACTUATOR param1 ...
  actuator_set: 0              # ... with param7 = 0
  pwm:                         # SERVO9_TRIM/MIN/MAX/REVERSED and the angle at MAX
    trim_us: 1500
    min_us: 1100
    max_us: 1900
    reversed: false
    limit_deg: 20.0
  rc_override_timeout_s: 3.0   # RC_OVERRIDE_TIME
  rates:                       # ArduSub's stream rates on SERIAL1 (its SRn_* defaults, measured
    heartbeat_hz: 1.0          # with ArduSub 4.7); SET_MESSAGE_INTERVAL changes them
    sys_status_hz: 2.0
    system_time_hz: 3.0        # real-time mode; in lockstep SYSTEM_TIME ends every frame
    attitude_hz: 10.0
    scaled_pressure2_hz: 2.0
    vfr_hud_hz: 10.0
    global_position_int_hz: 3.0
    servo_output_raw_hz: 2.0
  max_message_hz: 200.0
  frame_hz: 20.0               # lockstep frame = the service's tick
  lockstep_timeout_s: 1.0
  lockstep_spin_s: 0.0002      # poll for the command this long before blocking
  idle_heartbeat_s: 1.0
  max_peers: 4
  max_datagram_bytes: 1400     # one burst shares datagrams, as ArduPilot sends them
  battery_v: 29.6
  water_temperature_degc: 15.0
  home_lat_deg: 41.5242
  home_lon_deg: -70.6711
