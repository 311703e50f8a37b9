# aircraft.yaml: a 27-minute flight out of Toulouse-Blagnac (runway 14, 151 m).
# Take-off roll to 70 m/s, climb to 450 m, accelerate to 100 m/s, climb to 1500 m, coordinated
# standard-rate turns (3 deg/s: 28 deg of bank at 100 m/s), cruise, descent to 900 m, slow down,
# a 3 deg approach to the runway altitude, landing roll and stop.
# Total duration by the builder's formulas: about 1635 s (27 min).
description: "Take-off, climb to 1500 m, standard-rate turns, cruise, descent and landing."
vehicle: aircraft
imu_rate_hz: 100
initial:
  lat_deg: 43.6350
  lon_deg: 1.3560
  alt_m: 151
  heading_deg: 143
  speed_mps: 0
segments:
  - hold: {duration_s: 20}                           # lined up, brakes on
  - accelerate: {to_speed_mps: 70, accel_mps2: 2.5}  # take-off roll
  - climb: {to_alt_m: 450, rate_mps: 6}              # initial climb (4.9 deg)
  - accelerate: {to_speed_mps: 100, accel_mps2: 1.0}
  - climb: {to_alt_m: 1500, rate_mps: 8}             # climb to cruise altitude (4.6 deg)
  - turn: {angle_deg: 90, rate_dps: 3}               # standard-rate turn to the right
  - straight: {duration_s: 150}                      # cruise
  - turn: {angle_deg: -45, rate_dps: 3}
  - straight: {duration_s: 180}
  - turn: {angle_deg: 180, rate_dps: 3}              # turn back
  - straight: {duration_s: 240}
  - turn: {angle_deg: -90, rate_dps: 3}
  - straight: {duration_s: 90}
  - climb: {to_alt_m: 900, rate_mps: 5}              # descent
  - accelerate: {to_speed_mps: 75, accel_mps2: 0.5}  # slow down for the approach
  - turn: {angle_deg: 135, rate_dps: 3}              # onto the final approach
  - straight: {duration_s: 60}
  - climb: {to_alt_m: 151, angle_deg: 3}             # 3 deg glide path down to the runway
  - accelerate: {to_speed_mps: 0, accel_mps2: 2.0}   # landing roll
  - hold: {duration_s: 30}
# Aiding sensors (docs/aiding.md): an SBAS receiver whose antenna sits on top of the fuselage
# behind the IMU, and the air-data barometric altitude.
gnss:
  preset: sbas
  rate_hz: 5
  lever_arm_m: [-2.0, 0.0, -1.2]
baro:
  rate_hz: 25
  sigma_m: 0.5
  gm_sigma_m: 5.0
  gm_tau_s: 900
