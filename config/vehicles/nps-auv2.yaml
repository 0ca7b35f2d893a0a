# NPS AUV II vertical-plane SITL vehicle (Naval Postgraduate School, 5.3 m, 5443 kg).
# Coefficients: A. J. Healey and D. Lienard (1993), "Multivariable sliding mode control for
# autonomous diving and steering of unmanned underwater vehicles", IEEE Journal of Oceanic
# Engineering 18(3):327-339, nondimensional (prime system) table, as tabulated in
# T. I. Fossen's Marine Systems Simulator (npsauv.m). docs/sitl-model.md "A second vehicle" gives the
# conversion; the SITL's equations are the same 2-DOF structure (docs/sitl-model.md).
#
# Prime scaling, rho = 1025 kg/m^3, L = 5.3 m: r2 = rho/2 L^2 = 14396, r3 = rho/2 L^3 = 76299,
# r4 = rho/2 L^4 = 404387, r5 = rho/2 L^5 = 2143252. Dimensional = prime x:
#   Z_wdot, Z_uw(=Zw), Z_uu_delta(=Zds) ... r3, r2, r2;  Z_qdot, M_wdot ... r4;  M_qdot ... r5;
#   Z_uq(=Zq), M_uw(=Muw), M_uu_delta(=Mds) ... r3;  M_uq(=Muq) ... r4.
# Cross-flow drag: the source integrates a strip-theory drag, C_d = 0.6 over a 0.53 m breadth
# along the hull; for pure heave that is Z_ww = -rho/2 C_d b L, for pure pitch
# M_qq = -rho/2 C_d b (L/2)^4/2, and M_ww = 0 (fore and aft cancel).
# Left out (not in the 2-DOF plant): the bow planes (held at 0), the propeller-ratio terms
# (Zqn, Zwn, Zdsn, Mqn, Mwn, Mdsn: zero at the design propeller ratio, epsilon = 0), and every
# roll/yaw/sway coupling. Same signs as the SITL: NED, a positive stern plane pitches nose-down
# (Mds < 0). Neutrally buoyant (W = B = 53400 N), zG = 0.061 m, Iyy = 13587 kg m^2.
# Speed: 1.5 m/s (the operating point used here; Healey and Lienard fly about 1.5-2 m/s).
# Fin authority per inertia, |M_uu_delta| u^2 / (Iyy - M_qdot), is 0.14 rad/s^2 per rad at
# 1.5 m/s: 12x less than REMUS's 1.66.

plant:
  # rigid body and hydrostatics, origin at the centre of buoyancy
  mass_kg: 5443.4
  weight_n: 53400.0
  buoyancy_n: 53400.0
  zg_m: 0.061
  iyy_kg_m2: 13587.0
  # added mass (prime x r3, r4, r4, r5)
  z_wdot_kg: -18311.9          # Zwdot -2.4e-1
  z_qdot_kg_m_per_radian: -2749.8  # Zqdot -6.8e-3
  m_wdot_kg_m: -2749.8         # Mwdot -6.8e-3
  m_qdot_kg_m2_per_radian: -36435.3  # Mqdot -1.7e-2
  # lift and fin terms
  z_uw_kg_per_m: -4318.8       # Zw -3.0e-1 (x r2)
  z_uq_kg_per_radian: -10681.9 # Zq -1.4e-1 (x r3)
  m_uw_kg: 7629.9              # Muw 1.0e-1 (x r3)
  m_uq_kg_m_per_radian: -27498.3  # Muq -6.8e-2 (x r4)
  z_uu_delta_kg_per_m_radian: -1050.9  # Zds -7.3e-2 (x r2)
  m_uu_delta_kg_per_radian: -3128.3    # Mds -4.1e-2 (x r3)
  # quadratic cross-flow drag (strip theory, C_d 0.6, breadth 0.53 m)
  z_ww_kg_per_m: -863.8
  m_ww_kg: 0.0
  m_qq_kg_m2_per_radian2: -4018.6
  # speed loop, stern plane, integration
  speed_mps: 1.5
  speed_reference: water
  fin_tau_s: 0.1               # the source's actuator time constant
  fin_limit_deg: 20.0          # the source's stern-plane limit
  physics_hz: 200.0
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
  rates:                       # ArduSub default stream rates; SET_MESSAGE_INTERVAL changes them
    heartbeat_hz: 1.0
    sys_status_hz: 1.0
    system_time_hz: 1.0        # real-time mode; in lockstep SYSTEM_TIME ends every frame
    attitude_hz: 10.0
    scaled_pressure2_hz: 2.0
    vfr_hud_hz: 4.0
    global_position_int_hz: 4.0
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
