# Formula Student skidpad (figure of eight), as the lane-centre path driven by the car.
# Rules geometry: two pairs of concentric circles, inner diameter 15.25 m, outer 21.25 m, centres
# 18.25 m apart; the 3 m lane between them has its centre on a circle of radius
# 15.25/2 + 1.5 = 9.125 m. The two lane-centre circles touch at the crossing point (0, 0) on
# the line between the centres (0, -9.125) (right circle) and (0, +9.125) (left circle).
# Path: 15 m entry straight along +x (standing start) -> two right laps (clockwise) -> two left
# laps (anticlockwise) -> 15 m exit straight. The entry/exit length is layout dependent (15 m here).
# Lap markers = sector boundaries, each at the crossing point (timing line):
#   sector 0 entry | 1 right lap 1 | 2 right lap 2 (timed) | 3 left lap 1 | 4 left lap 2 (timed) | 5 exit
# Score (rules): the mean of the two timed laps = SpeedPlan.timed_time.
# The path crosses and overlaps itself by design: allow_crossing: true.
name: skidpad
description: FS skidpad, lane-centre radius 9.125 m, right laps then left laps
closed: false
standing_start: true
allow_crossing: true
width: 3.0
origin: [-15.0, 0.0]
heading_deg: 0.0
segments:
  - {straight: 15.0}
  - {arc: {radius: 9.125, angle_deg: -720.0}}
  - {arc: {radius: 9.125, angle_deg: 720.0}}
  - {straight: 15.0}
sectors: [15.000000, 72.334066, 129.668132, 187.002198, 244.336264]
sector_names: [entry, right_1, right_2, left_1, left_2, exit]
timed_sectors: [2, 4]
