# One plant, several noise seeds (auv-campaign config/campaigns/weak-remus.yaml --mode mavlink):
# the paper scenario on a REMUS-like vehicle whose every hydrodynamic coefficient is 0.6x
# REMUS's, at 1.1 m/s, judged by the fair per-plant spec: the plant `autopilot identify`
# is checked on (docs/identify.md). For the identified config, a copy of this file with
# service_config pointing at OUT.yaml.
name: weak-remus
description: >-
  Paper scenario (10 m step, +2 N net buoyancy, 0.1 m/s current down, coefficients x1.25
  and a 0.5 m jump after the plant's settling limit) on REMUS with every hydrodynamic
  coefficient x0.6 at 1.1 m/s; only the sensor noise differs between cases.
scenario: ../scenarios/paper.yaml
vehicle: ../vehicles/remus100.yaml
service_config: ../autopilot.yaml
controllers: [asmc, smc]
cases: 3
seed: 7
tick_hz: 20.0
vary:
  coefficient_factor: 0.6
  net_buoyancy_n: 2.0
  speed_mps: 1.1
spec: {}
