# drive_1h.yaml: one hour of mixed driving around Stuttgart: city, motorway, city.
# City: stops at lights (hold), right and left turns at 8-15 m/s, short hills.
# Motorway: 25-33 m/s, gentle bends (0.5-1.25 deg/s, <= 0.6 m/s^2 lateral) and long grades.
# Every segment is either given by duration_s or has a duration that is a round number by the
# builder's formulas (accelerate: |dv|/accel + ramp_s, turn: |angle|/rate + ramp_s, car ramps:
# accelerate 1 s, turn 1.5 s, climb 3 s), so the total is exactly 3600 s:
#   city, part 1      697   s
#   motorway         2417.5 s
#   city, part 2      485.5 s
#   total            3600   s
description: "One hour: city with stops, motorway at 25-33 m/s, city again."
vehicle: car
imu_rate_hz: 100
initial:
  lat_deg: 48.7758
  lon_deg: 9.1829
  alt_m: 245
  heading_deg: 30
  speed_mps: 0
segments:
  # ---- city, part 1 ----
  - hold: {duration_s: 30}                                   # 30
  - accelerate: {to_speed_mps: 12, accel_mps2: 1.5}          # 8 + 1 = 9
  - straight: {duration_s: 60}                               # 60
  - accelerate: {to_speed_mps: 8, accel_mps2: 2.0}           # 2 + 1 = 3
  - turn: {angle_deg: 90, rate_dps: 15}                      # 6 + 1.5 = 7.5
  - accelerate: {to_speed_mps: 14, accel_mps2: 1.5}          # 4 + 1 = 5
  - straight: {duration_s: 90}                               # 90
  - climb: {duration_s: 30, rate_mps: 0.8}                   # 30 (about +22 m)
  - straight: {duration_s: 20}                               # 20
  - climb: {duration_s: 30, rate_mps: -0.8}                  # 30 (and down again)
  - accelerate: {to_speed_mps: 0, accel_mps2: 2.0}           # 7 + 1 = 8
  - hold: {duration_s: 40}                                   # 40, traffic light
  - accelerate: {to_speed_mps: 10, accel_mps2: 2.0}          # 5 + 1 = 6
  - turn: {angle_deg: -90, rate_dps: 15}                     # 7.5
  - straight: {duration_s: 45}                               # 45
  - accelerate: {to_speed_mps: 15, accel_mps2: 1.25}         # 4 + 1 = 5
  - straight: {duration_s: 120}                              # 120
  - turn: {angle_deg: 45, rate_dps: 10}                      # 4.5 + 1.5 = 6
  - straight: {duration_s: 60}                               # 60
  - accelerate: {to_speed_mps: 0, accel_mps2: 2.5}           # 6 + 1 = 7
  - hold: {duration_s: 30}                                   # 30, traffic light
  - accelerate: {to_speed_mps: 12, accel_mps2: 1.5}          # 9
  - turn: {angle_deg: 90, rate_dps: 12}                      # 7.5 + 1.5 = 9
  - straight: {duration_s: 60}                               # 60
  # ---- motorway ----
  - accelerate: {to_speed_mps: 30, accel_mps2: 1.5}          # 12 + 1 = 13, on-ramp
  - straight: {duration_s: 300}                              # 300
  - turn: {angle_deg: 15, rate_dps: 1.0}                     # 15 + 1.5 = 16.5
  - straight: {duration_s: 240}                              # 240
  - climb: {duration_s: 120, rate_mps: 1.2}                  # 120 (4 % grade, about +140 m)
  - straight: {duration_s: 180}                              # 180
  - climb: {duration_s: 120, rate_mps: -1.2}                 # 120
  - turn: {angle_deg: -20, rate_dps: 1.0}                    # 20 + 1.5 = 21.5
  - straight: {duration_s: 179}                              # 179, fills the hour
  - accelerate: {to_speed_mps: 33, accel_mps2: 0.5}          # 6 + 1 = 7
  - straight: {duration_s: 300}                              # 300
  - turn: {angle_deg: 10, rate_dps: 0.5}                     # 20 + 1.5 = 21.5
  - straight: {duration_s: 200}                              # 200
  - accelerate: {to_speed_mps: 25, accel_mps2: 0.8}          # 10 + 1 = 11, road works
  - straight: {duration_s: 120}                              # 120
  - climb: {duration_s: 90, rate_mps: 0.6}                   # 90
  - turn: {angle_deg: -25, rate_dps: 1.25}                   # 20 + 1.5 = 21.5
  - climb: {duration_s: 90, rate_mps: -0.6}                  # 90
  - accelerate: {to_speed_mps: 30, accel_mps2: 1.0}          # 5 + 1 = 6
  - straight: {duration_s: 300}                              # 300
  - accelerate: {to_speed_mps: 14, accel_mps2: 1.0}          # 16 + 1 = 17, exit
  - turn: {angle_deg: 90, rate_dps: 10}                      # 9 + 1.5 = 10.5
  - accelerate: {to_speed_mps: 10, accel_mps2: 2.0}          # 2 + 1 = 3
  - straight: {duration_s: 30}                               # 30
  # ---- city, part 2 ----
  - accelerate: {to_speed_mps: 0, accel_mps2: 2.0}           # 5 + 1 = 6
  - hold: {duration_s: 45}                                   # 45, traffic light
  - accelerate: {to_speed_mps: 13, accel_mps2: 1.3}          # 10 + 1 = 11
  - straight: {duration_s: 90}                               # 90
  - turn: {angle_deg: -90, rate_dps: 12}                     # 9
  - straight: {duration_s: 120}                              # 120
  - climb: {duration_s: 30, rate_mps: 1.0}                   # 30
  - straight: {duration_s: 15}                               # 15
  - climb: {duration_s: 30, rate_mps: -1.0}                  # 30
  - accelerate: {to_speed_mps: 8, accel_mps2: 2.5}           # 2 + 1 = 3
  - turn: {angle_deg: 90, rate_dps: 18}                      # 5 + 1.5 = 6.5
  - accelerate: {to_speed_mps: 12, accel_mps2: 2.0}          # 2 + 1 = 3
  - straight: {duration_s: 80}                               # 80
  - accelerate: {to_speed_mps: 0, accel_mps2: 2.0}           # 6 + 1 = 7
  - hold: {duration_s: 30}                                   # 30, parked
