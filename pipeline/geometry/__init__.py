"""The geometry stage: smoothing, the solid part, and STL/3MF/STEP export.

Entry points (plain functions over plain data; heavy libraries load lazily):

- `pipeline.geometry.stage.shape(design, heightfield, out_dir, source)`:
  smooth, build, check, export; returns the geometry.json dict.
- `pipeline.geometry.stage.build_part(design, heightfield)`: the checked part
  in memory (`Part.mesh` is a trimesh, `Part.smoothed_heightfield` the
  meshed optical face), no files.
- `pipeline.geometry.heightmesh.heightfield_to_mesh(hf)`: a heightfield as an
  open trimesh surface with the tracers' triangulation.
"""
