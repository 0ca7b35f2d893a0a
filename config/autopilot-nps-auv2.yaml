# Service config for the NPS AUV II (SITL vehicle config/vehicles/nps-auv2.yaml, Healey and
# Lienard 1993): the shipped config/autopilot.yaml with the vehicle's nominal model in
# control.vehicle, converted from the same published table (the file's header gives the
# scaling). autopilot run --config config/autopilot-nps-auv2.yaml
tick_hz: 20.0            # control tick; the SITL's frame_hz must match in lockstep
clock: wall              # wall (real time) | vehicle (SITL lockstep, design §6.4)
align_to_telemetry: true # wall: put each deadline 2 ms (align_margin_s) after ATTITUDE arrives
engaged: true            # false: start "off" (elevator at trim) until a GCS sets AP_CONTROLLER
target_depth_m: null     # null: hold the first valid depth until a GCS sends a target
log_level: info

link:
  connect: udpout:127.0.0.1:14560   # SITL default; on a Pixhawk e.g. /dev/ttyAMA0,921600
  source_system: 1                  # the vehicle's sysid: we are one of its components
  source_component: 191             # MAV_COMP_ID_ONBOARD_COMPUTER
  vehicle_system: 1
  vehicle_component: 1
  allowed_sysids: []                # e.g. [255] to obey targets/PARAM_SET only from the GCS
  # MAVLink 2 signing (docs/service.md "Security"): a key file, mode 0600/0640, holding the
  # MAVProxy passphrase (key = SHA-256 of it, as `signing setup PASSPHRASE`), 64 hex
  # characters or 32 raw bytes. On: GCS requests must be signed, everything sent is signed.
  signing_key_file: null            # e.g. /etc/autopilot/signing.key
  accept_unsigned_telemetry: false  # true only for a flight controller that cannot sign
  signing_state_file: null          # e.g. /var/lib/autopilot/signing-ts (no-RTC computers)

telemetry:
  depth_source: scaled_pressure2    # scaled_pressure2 (Bar30) | vfr_hud | global_position_int
  surface_pa: null                  # null = the FC's BARO2_GND_PRESS (or a surface calibration)
  spec_grav: null                   # null = the FC's BARO_SPEC_GRAV; a number pins it
  fc_params_timeout_s: 1.0          # PARAM_REQUEST_READ answers awaited per attempt
  fc_params_attempts: 3
  surface_cal_samples: 50           # no GND_PRESS on the FC: average this many at the surface
  surface_cal_spread_m: 0.1         # readings further apart: not still, start again
  attitude_hz: 50.0                 # requested with SET_MESSAGE_INTERVAL; >= tick_hz
  depth_hz: 50.0
  servo_hz: 50.0
  feedback_servo: 9                 # SERVO_OUTPUT_RAW output carrying the elevator
  speed_source: config
  speed_mps: 1.5
  frozen_samples: 50                # identical readings in a row = stuck sensor (0 = off)
  depth_spike_m: 0.5                # spike gate: jump beyond this + depth_rate_max_mps*dt (0 = off)
  depth_rate_max_mps: 3.0
  depth_spike_confirm: 3            # agreeing outliers in a row = a real step, accepted

failsafe:
  stale_s: 0.5
  max_depth_m: 100.0
  max_pitch_deg: 45.0
  min_depth_m: 0.5                  # surface envelope: targets held no shallower; no climb above it
  safe_mode: trim                   # trim | nose_up (nose_up_deg of pitch-up fin)
  nose_up_deg: 5.0
  resume_ticks: 2
  reset_on_resume: true
  link_timeout_s: 1.0

output:
  form: servo                       # servo (DO_SET_SERVO) | rc_override | actuator (PX4)
  servo: 9                          # AUX1; SERVO9_FUNCTION on ArduSub, see docs/service.md
  rc_channel: 9
  gcs_sysid: 255                    # RC override is obeyed only from ArduSub's SYSID_MYGCS
  pwm: {trim_us: 1500, min_us: 1100, max_us: 1900, reversed: false, limit_deg: 20.0}

gcs:
  heartbeat_hz: 1.0
  status_hz: 5.0                    # NAMED_VALUE_FLOAT internals (0 = off)
  target_min_m: 0.0
  target_max_m: 50.0

record:
  path: null                        # e.g. /var/lib/autopilot/flight.jsonl (systemd StateDirectory)
  tlog: null
  flush_s: 1.0                      # rows handed to the OS at least this often (crash loss)
  sync_s: 1.0                       # fsync at least this often: power-cut loss <= flush_s + sync_s
  max_mb: 128.0                     # one file's budget; then flight.0001.jsonl, flight.0002.jsonl...
  keep: 28                          # files kept (28 x 128 MB = 3.6 GB: a day at 50 Hz)
  backlog_mb: 32.0                  # rows held in memory while the disk is stalled

# debug: {stall_tick_after_s: null}  # TEST HOOK only (watchdog tests): stalls the tick

# The control core's settings (autopilot/control/config.py) go here, only what you change,
# e.g. control: {controller: pid, pid: {depth_kp_radpm: 0.15}}
control:
  vehicle:                  # NPS AUV II, prime coefficients x rho/2 L^k (L = 5.3 m)
    iyy_kgm2: 13587.0
    m_qdot_kgm2: -36435.3     # Mqdot -1.7e-2 x r5
    m_uq_kgm: -27498.3        # Muq -6.8e-2 x r4
    m_uu_delta_kg: -3128.3    # Mds -4.1e-2 x r3
    weight_n: 53400.0
    zg_m: 0.061
    nominal_speed_mps: 1.5
