# car.yaml: a 17-minute city drive in hilly Lisbon.
# Three stops and parked at both ends (hold), right and left turns at junctions (8-13 m/s,
# <= 18 deg/s, lateral acceleration <= 3 m/s^2), gentle bends, and hills of 10-30 m up and down,
# at 8-17 m/s.
# Total duration by the builder's formulas (docs/profiles.md): about 1043 s (17.4 min).
description: "City drive with stops, left and right turns and hills (about 17 min)."
vehicle: car
imu_rate_hz: 100
initial:
  lat_deg: 38.7369
  lon_deg: -9.1427
  alt_m: 80
  heading_deg: 20
  speed_mps: 0
segments:
  - hold: {duration_s: 20}                          # engine running, parked
  - accelerate: {to_speed_mps: 12, accel_mps2: 1.5}
  - straight: {duration_s: 40}
  - accelerate: {to_speed_mps: 8, accel_mps2: 2.0}  # brake for the junction
  - turn: {angle_deg: 90, rate_dps: 18}             # right turn
  - accelerate: {to_speed_mps: 14, accel_mps2: 1.5}
  - straight: {distance_m: 600}
  - climb: {to_alt_m: 100, rate_mps: 1.0}           # up a 20 m hill
  - straight: {duration_s: 30}
  - climb: {to_alt_m: 80, rate_mps: 0.8}            # and down again
  - accelerate: {to_speed_mps: 0, accel_mps2: 2.0}
  - hold: {duration_s: 30}                          # traffic light
  - accelerate: {to_speed_mps: 10, accel_mps2: 1.5}
  - turn: {angle_deg: -90, rate_dps: 15}            # left turn
  - accelerate: {to_speed_mps: 16, accel_mps2: 1.0}
  - straight: {duration_s: 60}
  - turn: {angle_deg: 30, radius_m: 150}            # gentle bend to the right
  - straight: {duration_s: 60}
  - climb: {to_alt_m: 110, rate_mps: 1.2}           # a 30 m climb
  - straight: {duration_s: 45}
  - turn: {angle_deg: -45, rate_dps: 8}             # bend to the left at the top
  - climb: {to_alt_m: 95, rate_mps: 1.0}
  - accelerate: {to_speed_mps: 0, accel_mps2: 2.5}
  - hold: {duration_s: 30}                          # stop sign and traffic
  - accelerate: {to_speed_mps: 9, accel_mps2: 1.5}
  - turn: {angle_deg: 90, radius_m: 30}             # tight right turn
  - accelerate: {to_speed_mps: 13, accel_mps2: 1.2}
  - straight: {duration_s: 80}
  - turn: {angle_deg: 90, rate_dps: 12}             # right
  - straight: {duration_s: 80}
  - climb: {to_alt_m: 85, rate_mps: 0.8}            # down 10 m
  - accelerate: {to_speed_mps: 17, accel_mps2: 1.0}
  - straight: {duration_s: 60}
  - accelerate: {to_speed_mps: 11, accel_mps2: 1.5}
  - turn: {angle_deg: -90, rate_dps: 14}            # left
  - straight: {duration_s: 60}
  - accelerate: {to_speed_mps: 0, accel_mps2: 2.0}
  - hold: {duration_s: 25}                          # traffic light
  - accelerate: {to_speed_mps: 8, accel_mps2: 1.5}
  - turn: {angle_deg: 180, rate_dps: 18}            # around a roundabout-sized loop
  - straight: {duration_s: 50}
  - turn: {angle_deg: -90, rate_dps: 16}            # left into the car park
  - straight: {duration_s: 40}
  - accelerate: {to_speed_mps: 0, accel_mps2: 1.5}
  - hold: {duration_s: 20}                          # parked
# The IMU: an automotive-grade MEMS part (docs/imu-errors.md); --imu ideal gives the error-free
# IMU, --imu GRADE another grade.
imu: {grade: automotive}
# Aiding sensors (docs/aiding.md): a roof antenna above the rear axle, the rear right wheel's
# speed sensor, a barometer in the IMU box.
gnss:
  preset: standalone
  rate_hz: 5
  lever_arm_m: [-0.6, 0.0, -1.3]
  outages:
    - {start_s: 300, end_s: 320}                    # under a viaduct
  dropout_probability: 0.01
odometer:
  rate_hz: 10
  lever_arm_m: [-1.3, 0.75, 0.3]
  scale_factor_percent: 0.5
  sigma_mps: 0.02
  pulses_per_m: 40
baro: {rate_hz: 10}
