"""Load pipeline shape's GDML in Geant4 (geant4-pybind): the trap as a world, the part in your own world.

    python docs/examples/load_gdml.py OUT/trap.gdml OUT/reflector.gdml

Offline, set GEANT4_DATA_DIR (and G4ENSDFSTATEDATA to a folder holding an
empty ENSDFSTATE.dat) first, as docs/geant4.md explains.  The same calls in
C++ are in docs/geant4.md.
"""

import sys

from geant4_pybind import (G4Box, G4GDMLParser, G4LogicalSkinSurface, G4LogicalVolume, G4NistManager,
                           G4PVPlacement, G4ThreeVector, eV, mm)

trap_file, reflector_file = sys.argv[1], sys.argv[2]

# 1. The whole trap as the world: hand it to your run manager as the detector construction's world.
trap = G4GDMLParser()
trap.Read(trap_file, False)            # False: do not fetch the schema (offline)
world = trap.GetWorldVolume()          # a G4VPhysicalVolume; return it from Construct()
names = [world.GetLogicalVolume().GetDaughter(k).GetName()
         for k in range(world.GetLogicalVolume().GetNoDaughters())]
print("trap world:", world.GetName(), "with", len(names), "volumes:",
      ", ".join(n for n in names if not n.startswith("reflector_")),
      f"and {sum(n.startswith('reflector_') for n in names)} reflector tiles")

# 2. Only the part, placed in a world of your own, in the box frame (mm).
part = G4GDMLParser()
part.Read(reflector_file, False)
reflector = part.GetVolume("reflector")              # G4LogicalVolume, its skin surface attached
air = G4NistManager.Instance().FindOrBuildMaterial("G4_AIR")
my_world = G4LogicalVolume(G4Box("my_world", 500 * mm, 500 * mm, 500 * mm), air, "my_world")
G4PVPlacement(None, G4ThreeVector(0, 0, 0), reflector, "reflector", my_world, False, 0, True)
surface = G4LogicalSkinSurface.GetSurface(reflector).GetSurfaceProperty()
reflectivity = surface.GetMaterialPropertiesTable().GetProperty("REFLECTIVITY").Value(2.883 * eV)
print("reflector:", reflector.GetSolid().GetEntityType(), reflector.GetSolid().GetNumberOfFacets(),
      "facets; surface", surface.GetName(), "REFLECTIVITY", reflectivity)
