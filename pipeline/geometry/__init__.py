"""The geometry stage: smoothing, the solid part, and STL/3MF/STEP export."""
