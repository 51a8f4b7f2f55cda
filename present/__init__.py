"""Presentation: what a user looks at, above the physics (`sims`) and the domain (`wgp`), below `cli`.

- `viewer` (`wgp view`: a candidate, its grasp pool, template path and executed trajectory in meshcat, with
  the camera framing it and a legend);
- `server` (the meshcat server on 127.0.0.1, the HTML export and its headless-Chromium screenshot);
- `report` (`wgp report`: HTML and markdown of every pipeline stage, with matplotlib plots).

`import present` loads neither: meshcat and matplotlib (the `sim` extra) load inside the functions that draw.
"""
