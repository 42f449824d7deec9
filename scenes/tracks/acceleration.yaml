# Formula Student acceleration: 75 m straight from a standing start (start line at s = 0,
# finish at s = 75 m). Body of a scene's `track:` section.
name: acceleration
description: FS acceleration, 75 m straight
closed: false
standing_start: true
width: 4.0
segments:
  - {straight: 75.0}
