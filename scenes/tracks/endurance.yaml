# Endurance lap (closed, ~927 m, anticlockwise): start/finish straight, chicanes, an infield
# hairpin excursion, two 7 m hairpins, slaloms, a long sweeper. The two straights marked
# "closure" were solved so the lap closes exactly (position and heading).
# Body of a scene's `track:` section (see ti_vehsim/track/spec.py).
name: endurance
description: FS-style endurance lap, ~0.93 km, 4 m wide, anticlockwise
closed: true
width: 4.0
sectors: [309.0, 618.0]
segments:
  - {straight: 84.316}   # closure
  - {arc: {angle_deg: -30.0, radius: 20.0}}
  - {arc: {angle_deg: 30.0, radius: 20.0}}
  - {straight: 40.0}
  - {clothoid: {curvature_end: 0.05555555555555555, curvature_start: 0.0, length: 8.0}}
  - {arc: {angle_deg: 70.0, radius: 18.0}}
  - {clothoid: {curvature_end: 0.0, curvature_start: 0.05555555555555555, length: 8.0}}
  - {straight: 15.0}
  - {arc: {angle_deg: -90.0, radius: 10.0}}
  - {straight: 40.0}
  - {arc: {angle_deg: 180.0, radius: 8.0}}
  - {straight: 35.0}
  - {arc: {angle_deg: -90.0, radius: 10.0}}
  - {straight: 45.0}
  - {arc: {angle_deg: -100.0, radius: 7.0}}
  - {straight: 25.0}
  - {arc: {angle_deg: 160.0, radius: 7.0}}
  - {straight: 25.0}
  - {arc: {angle_deg: -35.0, radius: 15.0}}
  - {arc: {angle_deg: 35.0, radius: 15.0}}
  - {straight: 30.0}
  - {arc: {angle_deg: 20.0, radius: 12.0}}
  - {arc: {angle_deg: -40.0, radius: 12.0}}
  - {arc: {angle_deg: 40.0, radius: 12.0}}
  - {arc: {angle_deg: -40.0, radius: 12.0}}
  - {arc: {angle_deg: 20.0, radius: 12.0}}
  - {straight: 20.0}
  - {clothoid: {curvature_end: 0.04, curvature_start: 0.0, length: 10.0}}
  - {arc: {angle_deg: 1.6169, radius: 25.0}}
  - {clothoid: {curvature_end: 0.0, curvature_start: 0.04, length: 10.0}}
  - {straight: 30.0}
  - {arc: {angle_deg: -90.0, radius: 9.0}}
  - {straight: 15.0}
  - {arc: {angle_deg: 90.0, radius: 9.0}}
  - {straight: 20.0}
  - {arc: {angle_deg: 90.0, radius: 10.0}}
  - {straight: 47.973}   # closure
  - {arc: {angle_deg: -20.0, radius: 15.0}}
  - {arc: {angle_deg: 40.0, radius: 15.0}}
  - {arc: {angle_deg: -20.0, radius: 15.0}}
  - {straight: 47.973}   # closure
  - {arc: {angle_deg: -25.0, radius: 12.0}}
  - {arc: {angle_deg: 50.0, radius: 12.0}}
  - {arc: {angle_deg: -50.0, radius: 12.0}}
  - {arc: {angle_deg: 25.0, radius: 12.0}}
  - {straight: 30.0}
  - {arc: {angle_deg: -60.0, radius: 8.0}}
  - {arc: {angle_deg: 60.0, radius: 8.0}}
  - {straight: 15.0}
  - {arc: {angle_deg: 90.0, radius: 12.0}}
  - {straight: 10.0}
