"""Read a GDML with Geant4's own G4GDMLParser and say what Geant4 sees in it.

    python -m pipeline.geant4.inspect out/trap.gdml      # one JSON object on stdout

For each logical volume: its solid (type, facets when tessellated), its
material (and RINDEX), and its skin surface with the surface's model,
finish, type and property values at the photon energy.  The tests use it to
prove that Geant4 reads back what `pipeline.geometry.gdml` wrote;
docs/geant4.md shows the same calls for a user's own code.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys


def inspect(path: str) -> dict:
    """What G4GDMLParser reads from `path` (runs Geant4 in this process)."""
    from pipeline.geant4 import runtime

    os.environ.update({k: v for k, v in runtime.worker_environment(path).items() if k not in os.environ})
    log = io.StringIO()
    with contextlib.redirect_stdout(log):
        import geant4_pybind as g4

        from pipeline.geometry.gdml import PHOTON_ENERGY_EV

        parser = g4.G4GDMLParser()
        parser.Read(path, False)
        world = parser.GetWorldVolume()
        energy = PHOTON_ENERGY_EV * g4.eV
        volumes = {}
        logical = [world.GetLogicalVolume()]
        wl = world.GetLogicalVolume()
        logical += [wl.GetDaughter(k).GetLogicalVolume() for k in range(wl.GetNoDaughters())]
        for lv in logical:
            solid = lv.GetSolid()
            entry = {"solid": str(solid.GetEntityType()), "material": str(lv.GetMaterial().GetName())}
            if entry["solid"] == "G4TessellatedSolid":
                entry["facets"] = int(solid.GetNumberOfFacets())
            mpt = lv.GetMaterial().GetMaterialPropertiesTable()
            if mpt is not None and mpt.GetProperty("RINDEX") is not None:
                entry["RINDEX"] = float(mpt.GetProperty("RINDEX").Value(energy))
            skin = g4.G4LogicalSkinSurface.GetSurface(lv)
            if skin is not None:
                surface = skin.GetSurfaceProperty()
                props = {}
                smpt = surface.GetMaterialPropertiesTable()
                for name in ("REFLECTIVITY", "EFFICIENCY", "TRANSMITTANCE", "SPECULARSPIKECONSTANT",
                             "SPECULARLOBECONSTANT", "BACKSCATTERCONSTANT"):
                    vec = smpt.GetProperty(name) if smpt is not None else None
                    if vec is not None:
                        props[name] = float(vec.Value(energy))
                entry["surface"] = {"name": str(surface.GetName()), "model": _enum(surface.GetModel()),
                                    "finish": _enum(surface.GetFinish()), "type": _enum(surface.GetType()),
                                    "properties": props}
            volumes[str(lv.GetName())] = entry
    return {"file": path, "world": str(world.GetLogicalVolume().GetName()),
            "daughters": int(wl.GetNoDaughters()),
            "skin_surfaces": int(g4.G4LogicalSkinSurface.GetNumberOfSkinSurfaces()),
            "volumes": volumes}


def _enum(value) -> str:
    """A Geant4 enum's name ("unified", "polished", "dielectric_metal")."""
    return str(getattr(value, "name", value))


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    print(json.dumps(inspect(argv[0])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
