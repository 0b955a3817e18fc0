"""The Geant4 application that traces a trap.gdml (runs inside a worker process only).

Geometry: the GDML, read by G4GDMLParser (materials, solids, optical
surfaces as written by `pipeline.geometry.gdml`).  Physics: G4OpticalPhysics
alone (G4OpBoundaryProcess at every surface), in a modular list whose one
other constructor makes the particles it expects.  Primaries: the photons
the caller sampled from our stream, `BATCH` per event.  Geant4's own random
numbers (reflectivity and efficiency draws) are reseeded for every photon
from (seed, photon id), so a photon's fate does not depend on how the
photons are split across events or workers.

Python runs at four places only, each kept small:
- once per photon: the primary (gun) and the tracking actions (reseed; tally);
- once per detection: the sensors' sensitive detector;
- once per step: the stepping action, which asks the step's length (a
  reflection is a step onto the surface and a zero-length step back, see
  `_Stepping`), counts, and touches the track only at the reflection cap.
"""

from __future__ import annotations

import geant4_pybind as g4
import numpy as np

from pipeline.geometry.gdml import PHOTON_ENERGY_EV, SENSOR_PREFIX

from pipeline.geant4.app_codes import (END_CODES, OUT_ABSORBED, OUT_DETECTED, OUT_ESCAPED,  # noqa: F401
                                       OUT_LIMIT)
#: Photons per Geant4 event.
BATCH = 2000

_MASK63 = (1 << 63) - 1


def photon_seed(seed: int, photon: int) -> int:
    """A 31-bit seed for Geant4's engine from (seed, photon): SplitMix64 of both."""
    z = (seed * 0x9E3779B97F4A7C15 + photon * 0xBF58476D1CE4E5B9 + 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
    return int((z ^ (z >> 31)) & 0x7FFFFFFF) or 1


class _Particles(g4.G4VPhysicsConstructor):
    """The particles G4OpticalPhysics expects to exist; no processes of their own."""

    def __init__(self):
        super().__init__("particles")

    def ConstructParticle(self):
        g4.G4OpticalPhoton.OpticalPhotonDefinition()
        g4.G4Electron.ElectronDefinition()
        g4.G4Positron.PositronDefinition()
        g4.G4Gamma.GammaDefinition()

    def ConstructProcess(self):
        pass


class _Physics(g4.G4VModularPhysicsList):
    def __init__(self):
        super().__init__()
        self.RegisterPhysics(_Particles())
        self.RegisterPhysics(g4.G4OpticalPhysics())


class _Detector(g4.G4VUserDetectorConstruction):
    def __init__(self, gdml: str):
        super().__init__()
        self.gdml = gdml
        self.parser = g4.G4GDMLParser()

    def Construct(self):
        # validate=False: the schema named in the file is a URL, and this runs offline
        self.parser.Read(self.gdml, False)
        return self.parser.GetWorldVolume()


class _SensorSD(g4.G4VSensitiveDetector):
    """Called by G4OpBoundaryProcess when it detects a photon on sensor `index`."""

    def __init__(self, name: str, index: int, tally):
        super().__init__(name)
        self.index = index
        self.tally = tally

    def ProcessHits(self, step, history):
        self.tally.sensor_hit = self.index
        return True


class _Primaries(g4.G4VUserPrimaryGeneratorAction):
    def __init__(self, photons: dict):
        super().__init__()
        self.o = photons["origins"].tolist()
        self.d = photons["dirs"].tolist()
        self.p = photons["polarisations"].tolist()
        self.n = len(self.o)
        self.next = 0
        self.event_first = [0]
        self.gun = g4.G4ParticleGun(1)
        self.gun.SetParticleDefinition(g4.G4OpticalPhoton.Definition())
        self.gun.SetParticleEnergy(PHOTON_ENERGY_EV * g4.eV)

    def GeneratePrimaries(self, event):
        lo, hi = self.next, min(self.n, self.next + BATCH)
        self.event_first.append(lo)
        self.next = hi
        gun, V = self.gun, g4.G4ThreeVector
        for i in range(lo, hi):
            gun.SetParticlePosition(V(*self.o[i]))       # mm: Geant4's unit of length
            gun.SetParticleMomentumDirection(V(*self.d[i]))
            gun.SetParticlePolarization(V(*self.p[i]))
            gun.GeneratePrimaryVertex(event)


class _Tally:
    """Per-photon outcomes, filled by the tracking, stepping and sensor actions."""

    def __init__(self, n: int, seed: int, first_photon: int, max_reflections: int, end_codes: dict):
        self.outcome = np.full(n, -1, np.int8)
        self.nref = np.zeros(n, np.int32)
        self.sensor = np.full(n, -1, np.int16)
        self.end = np.full(n, -1, np.int8)
        self.steps = np.zeros(n, np.int64)
        self.seed, self.first, self.cap = seed, first_photon, max_reflections
        self.end_codes = end_codes          # physical volume name -> END_CODES value
        self.refracting = False             # a guide in the trap: refractions are steps too
        self.irregular = 0
        self.real = 0
        self.sensor_hit = -1
        self.index = 0
        self.count = 0


class _Tracking(g4.G4UserTrackingAction):
    def __init__(self, tally: _Tally, primaries: _Primaries):
        super().__init__()
        self.t = tally
        self.primaries = primaries

    def PreUserTrackingAction(self, track):
        t = self.t
        t.index = self.primaries.event_first[-1] + track.GetTrackID() - 1
        t.count = 0
        t.real = 0
        t.sensor_hit = -1
        g4.G4Random.setTheSeed(photon_seed(t.seed, t.first + t.index))

    def PostUserTrackingAction(self, track):
        t, i, n = self.t, self.t.index, self.t.count
        t.steps[i] = t.real + n
        regular = n <= t.cap and not t.refracting     # then every hit is a reflection or the last
        if t.sensor_hit >= 0:
            t.outcome[i], t.nref[i], t.sensor[i] = OUT_DETECTED, n, t.sensor_hit
            t.end[i] = END_CODES["sensor"]
        else:
            volume = track.GetNextVolume()
            if volume is None:               # left the world: out of the trap
                t.outcome[i], t.nref[i], t.end[i] = OUT_ESCAPED, n, END_CODES["escaped"]
            elif n > t.cap:                  # stopped by the stepping action on reflection cap + 1
                t.outcome[i], t.nref[i], t.end[i] = OUT_LIMIT, t.cap, END_CODES["limit"]
            elif t.end_codes.get(track.GetVolume().GetName()) == END_CODES["window"]:
                # its last step ran inside the window: the dichroic let it through
                t.outcome[i], t.nref[i], t.end[i] = OUT_ESCAPED, n, END_CODES["window"]
                regular = False
            elif n == t.cap and t.end_codes.get(volume.GetName()) != END_CODES["guide"]:
                # absorbed at the hit that would have been reflection cap + 1: lost at the cap
                t.outcome[i], t.nref[i], t.end[i] = OUT_LIMIT, t.cap, END_CODES["limit"]
            else:                            # absorbed: on a surface (REFLECTIVITY, EFFICIENCY) or in a bulk
                t.outcome[i], t.nref[i] = OUT_ABSORBED, n
                t.end[i] = t.end_codes.get(volume.GetName(), END_CODES["escaped"])
        if regular and t.real != n + 1:
            t.irregular += 1


class _Stepping(g4.G4UserSteppingAction):
    """Counts reflections: each is a step onto the surface and a zero-length step back.

    At a reflection Geant4 ends the step on the surface with its post-step point
    in the volume behind it, reflects the momentum, and then takes a
    zero-length step back into the volume the photon came from.  A refraction
    (into a light guide) is a step onto the surface followed by a real step
    beyond it.  So the zero-length steps count the reflections exactly.
    """

    def __init__(self, tally: _Tally):
        super().__init__()
        self.t = tally
        self.kill = g4.G4TrackStatus.fStopAndKill

    def UserSteppingAction(self, step):
        t = self.t
        if step.GetStepLength() > 0.0:
            t.real += 1
            return
        t.count += 1
        if t.count > t.cap:              # reflection cap + 1: lost at the cap
            step.GetTrack().SetTrackStatus(self.kill)


class _Actions(g4.G4VUserActionInitialization):
    def __init__(self, primaries, tally):
        super().__init__()
        self.primaries, self.tally = primaries, tally

    def Build(self):
        self.SetUserAction(self.primaries)
        self.SetUserAction(_Tracking(self.tally, self.primaries))
        self.SetUserAction(_Stepping(self.tally))


def _end_codes(world) -> dict:
    """Physical volume name -> END_CODES, from the logical names gdml.py writes."""
    codes = {}
    lv = world.GetLogicalVolume()
    for k in range(lv.GetNoDaughters()):
        pv = lv.GetDaughter(k)
        name = pv.GetLogicalVolume().GetName()
        if name.startswith(SENSOR_PREFIX):
            kind = "sensor"
        elif name.startswith("wall"):
            kind = "walls"
        elif name.startswith("reflector"):       # one part, or the tiles of a heightfield
            kind = "reflector"
        elif name in ("window", "guide"):
            kind = name
        else:
            continue
        codes[pv.GetName()] = END_CODES[kind]
    return codes


def run(gdml: str, photons: dict, seed: int, first_photon: int, max_reflections: int) -> dict:
    """Trace the given photons through the trap in `gdml`; per-photon outcome arrays.

    Parameters
    ----------
    photons : dict
        ``origins (n, 3)`` mm, ``dirs (n, 3)`` unit, ``polarisations (n, 3)`` unit.
    """
    import time

    n = len(photons["origins"])
    t0 = time.perf_counter()
    run_manager = g4.G4RunManagerFactory.CreateRunManager(g4.G4RunManagerType.Serial)
    detector = _Detector(gdml)
    run_manager.SetUserInitialization(detector)
    run_manager.SetUserInitialization(_Physics())
    primaries = _Primaries(photons)
    ui = g4.G4UImanager.GetUIpointer()
    ui.ApplyCommand("/process/optical/boundary/setInvokeSD true")
    ui.ApplyCommand("/process/optical/verbose 0")
    ui.ApplyCommand("/run/verbose 0")
    ui.ApplyCommand("/event/verbose 0")
    ui.ApplyCommand("/tracking/verbose 0")
    run_manager.Initialize()
    world = detector.parser.GetWorldVolume()
    tally = _Tally(n, seed, first_photon, max_reflections, _end_codes(world))
    tally.refracting = END_CODES["guide"] in tally.end_codes.values()
    sd_manager = g4.G4SDManager.GetSDMpointer()
    detectors = []
    k = 0
    while True:
        lv = g4.G4LogicalVolumeStore.GetInstance().GetVolume(f"{SENSOR_PREFIX}{k}", False)
        if lv is None:
            break
        sd = _SensorSD(f"{SENSOR_PREFIX}{k}_sd", k, tally)
        sd_manager.AddNewDetector(sd)
        lv.SetSensitiveDetector(sd)
        detectors.append(sd)
        k += 1
    if not detectors:
        raise ValueError(f"{gdml}: no sensor volume ({SENSOR_PREFIX}0, ...)")
    actions = _Actions(primaries, tally)
    run_manager.SetUserInitialization(actions)
    t1 = time.perf_counter()
    run_manager.BeamOn((n + BATCH - 1) // BATCH)
    t2 = time.perf_counter()
    if (tally.outcome < 0).any():
        raise RuntimeError(f"{int((tally.outcome < 0).sum())} photons were never tracked")
    return {"outcome": tally.outcome, "nref": tally.nref, "sensor": tally.sensor, "end": tally.end,
            "steps": tally.steps, "irregular": np.int64(tally.irregular), "sensors": np.int64(len(detectors)),
            "init_s": np.float64(t1 - t0), "beam_s": np.float64(t2 - t1)}
