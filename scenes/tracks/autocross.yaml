# Autocross-style sprint (open, ~862 m): slaloms (cones ~10 m apart), hairpins (6.5 m on the
# centreline, switchbacks 13 m apart), chicanes, sweepers with clothoid entries. Standing start.
# Body of a scene's `track:` section (see ti_vehsim/track/spec.py). Built from segments so the
# curvature is exact; heading 0 = +x, arc angle > 0 turns left.
name: autocross
description: FS-style autocross sprint, ~0.86 km, 4 m wide
closed: false
standing_start: true
width: 4.0
sectors: [287.0, 575.0]
segments:
  - {straight: 40.0}
  - {arc: {angle_deg: 25.0, radius: 12.0}}
  - {arc: {angle_deg: -50.0, radius: 12.0}}
  - {arc: {angle_deg: 50.0, radius: 12.0}}
  - {arc: {angle_deg: -50.0, radius: 12.0}}
  - {arc: {angle_deg: 50.0, radius: 12.0}}
  - {arc: {angle_deg: -25.0, radius: 12.0}}
  - {straight: 30.0}
  - {arc: {angle_deg: 180.0, radius: 6.5}}
  - {straight: 35.0}
  - {arc: {angle_deg: -180.0, radius: 6.5}}
  - {straight: 60.0}
  - {arc: {angle_deg: -40.0, radius: 15.0}}
  - {arc: {angle_deg: 80.0, radius: 15.0}}
  - {arc: {angle_deg: -40.0, radius: 15.0}}
  - {straight: 40.0}
  - {clothoid: {curvature_end: -0.05, curvature_start: 0.0, length: 10.0}}
  - {arc: {angle_deg: -90.0, radius: 20.0}}
  - {clothoid: {curvature_end: 0.0, curvature_start: -0.05, length: 10.0}}
  - {straight: 40.0}
  - {arc: {angle_deg: 90.0, radius: 9.0}}
  - {straight: 30.0}
  - {arc: {angle_deg: 40.0, radius: 10.0}}
  - {arc: {angle_deg: -40.0, radius: 10.0}}
  - {straight: 30.0}
  - {clothoid: {curvature_end: 0.08333333333333333, curvature_start: 0.0, length: 8.0}}
  - {arc: {angle_deg: 90.0, radius: 12.0}}
  - {clothoid: {curvature_end: 0.0, curvature_start: 0.08333333333333333, length: 8.0}}
  - {straight: 50.0}
  - {arc: {angle_deg: -90.0, radius: 9.0}}
  - {straight: 20.0}
  - {arc: {angle_deg: 25.0, radius: 12.0}}
  - {arc: {angle_deg: -50.0, radius: 12.0}}
  - {arc: {angle_deg: 50.0, radius: 12.0}}
  - {arc: {angle_deg: -50.0, radius: 12.0}}
  - {arc: {angle_deg: 50.0, radius: 12.0}}
  - {arc: {angle_deg: -25.0, radius: 12.0}}
  - {straight: 40.0}
  - {arc: {angle_deg: 180.0, radius: 6.5}}
  - {straight: 30.0}
  - {arc: {angle_deg: -180.0, radius: 6.5}}
  - {straight: 60.0}
