"""The third engine: Geant4 (geant4-pybind), tracing the trap from its GDML.

- `engine`: the caller's side, `trace_gdml` / `trace_geant4` -> `TraceResult`
  (the same photons as the other engines: start points and directions come
  from `pipeline.trace.sources`); it runs the Geant4 application in worker
  processes and never imports Geant4 itself.
- `runtime`: is Geant4 installed, and the offline environment it runs in.
- `app`: the Geant4 application (physics list, actions); imported only by
  `worker`, the process that runs it.

Geant4 is an optional extra (`pip install 'reflector-pipeline[geant4]'`).
"""
