"""A scenario placed on the bench by an image registration: the robot's measured base pose
becomes the scenario's entry.

A scenario's anatomy frame is that of the images its structures, targets and landmarks come
from (an imported patient: Slicer's world frame, in the scenario's ``coordinates``
convention); its ``entry`` is the robot base at insertion 0 and roll 0 in that frame
(``anatomy point = entry.base_pose(0, 0) @ base point``). Before a registration the entry is
*planned* (the importer's nostril point and direction). On the bench ``tacter register
--fiducials`` measures ``base <- image``; the registered scenario keeps every patient
coordinate as it was (targets as picked in Slicer, structure files and the scenario's
``registration``) and replaces the entry by the measured base pose. The scenario's
``registration`` key is *not* the place: it moves structure files only, so targets, entry and
landmarks (written in anatomy mm) would no longer match the structures.

The new scenario file is written beside the source (same folder, so its relative mesh,
label-map and robot paths hold; the source is not touched), validated by loading it before it
is written, atomically, with an ``image_registration`` block recording where it came from
(markups, registration file, FRE, TRE estimates, date, the planned entry).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tacter_ctrl.anatomy.errors import ScenarioError
from tacter_ctrl.anatomy.scenario import Scenario, load_scenario, scenario_from_dict
from tacter_ctrl.yaml_io import load_yaml_file

#: Top-level key of a registered scenario's provenance.
PROVENANCE_KEY = "image_registration"
#: Suffix of the default output name: ``scenario.yaml`` -> ``scenario.registered.yaml``.
REGISTERED_SUFFIX = ".registered"

_RAS_FROM_LPS = np.diag([-1.0, -1.0, 1.0, 1.0])


def anatomy_from_lps(scenario: Scenario) -> np.ndarray:
    """(4, 4), m: points in LPS (DICOM's patient frame, what
    :func:`hardware.registration.read_markups` returns) -> the scenario's anatomy frame, the
    frame its targets, landmarks and entry are written in (Slicer's world frame for an
    imported scenario): the convention change to the scenario's ``coordinates``. Fiducials are
    picked in that frame, like the targets; the scenario's ``registration`` (structure files ->
    anatomy frame) does not apply to them."""
    return _RAS_FROM_LPS.copy() if scenario.coordinates == "RAS" else np.eye(4)


def default_output(source: str | Path) -> Path:
    """``<folder>/<name>.registered.yaml`` beside the source scenario file."""
    source = Path(source)
    stem = source.name[:-len(source.suffix)] if source.suffix else source.name
    return source.with_name(f"{stem}{REGISTERED_SUFFIX}{source.suffix or '.yaml'}")


def registered_output(source: str | Path, out: str | Path | None = None) -> Path:
    """The registered scenario's file: ``out`` (default :func:`default_output`), refused
    (ScenarioError, one line) outside the source's folder, whose relative mesh, label-map and
    robot paths it shares, or equal to the source, which is never overwritten; a source that
    is itself a registered scenario is refused (register the scenario it came from)."""
    source = Path(source)
    doc = load_yaml_file(source, ScenarioError, what="scenario file")
    prov = doc.get(PROVENANCE_KEY) if isinstance(doc, dict) else None
    if prov is not None:
        was = prov.get("source_scenario", "?") if isinstance(prov, dict) else "?"
        raise ScenarioError(str(source), PROVENANCE_KEY, f"already a registered scenario (of "
                            f"{was}): register that one again, it keeps the planned entry")
    out = default_output(source) if out is None else Path(out)
    folder = source.resolve().parent
    if out.resolve().parent != folder:
        eg = folder / default_output(source).name
        raise ScenarioError(str(out), "", f"the registered scenario must be written in the "
                            f"source scenario's folder {folder} (its mesh, label-map and robot "
                            f"paths are relative to it), e.g. {eg}")
    if out.resolve() == source.resolve():
        raise ScenarioError(str(out), "", "that is the source scenario, never overwritten: "
                            f"give another name (default {default_output(source).name})")
    return out


def entry_from_base_pose(anatomy_from_base: np.ndarray, insertion_mm: Sequence[float]) -> dict:
    """The scenario ``entry`` block (mm) of the base frame ``anatomy_from_base`` ((4, 4), m,
    rigid): origin, z (insertion direction) and x (roll reference)."""
    M = np.asarray(anatomy_from_base, float)
    return {"point_mm": [round(float(x) * 1e3, 6) for x in M[:3, 3]],
            "direction": [round(float(x), 9) for x in M[:3, 2]],
            "roll_reference": [round(float(x), 9) for x in M[:3, 0]],
            "insertion_mm": [float(x) for x in insertion_mm]}


def write_registered_scenario(source: str | Path, base_from_image: np.ndarray, *,
                              out: str | Path | None = None,
                              provenance: dict | None = None,
                              scenario: Scenario | None = None
                              ) -> tuple[Path, Scenario, dict]:
    """Write the scenario ``source`` with its entry at the measured robot base.

    Parameters
    ----------
    source : scenario file (YAML).
    base_from_image : (4, 4) float, m, rigid: image (LPS) -> robot base at insertion 0 and
        roll 0 (``tacter register --fiducials``: base <- tracker <- image).
    out : the new scenario file; default :func:`default_output`. Must be in the source's
        folder (its data paths are relative to it) and must not be the source.
    provenance : JSON-ready mapping stored under ``image_registration`` (markups, FRE, TRE,
        date, ...); the planned entry and the entry's shift from it are added here.
    scenario : ``source`` already loaded (None: loaded here).

    Returns
    -------
    (path written, the loaded registered Scenario, the provenance block written)

    Raises
    ------
    ScenarioError
        A bad source, an output elsewhere or equal to the source, or a registered scenario
        that does not load (e.g. the measured base lies outside the scene or inside a
        critical structure: the registration or the mount is wrong). Nothing is written then.
    """
    import datetime

    import yaml

    from tacter_ctrl.fileio import atomic_write

    source = Path(source)
    out = registered_output(source, out)
    scen = load_scenario(source) if scenario is None else scenario
    M = np.asarray(base_from_image, float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise ScenarioError(str(source), PROVENANCE_KEY, "base_from_image: need a finite 4x4 "
                            "matrix")
    anatomy_from_base = anatomy_from_lps(scen) @ np.linalg.inv(M)
    doc = load_yaml_file(source, ScenarioError, what="scenario file")
    planned = scen.entry
    raw_entry = doc.get("entry") if isinstance(doc.get("entry"), dict) else {}
    new_entry = entry_from_base_pose(anatomy_from_base,
                                     raw_entry.get("insertion_mm", [0.0, 45.0]))
    cos_tilt = float(np.clip(np.dot(planned.direction, anatomy_from_base[:3, 2]), -1.0, 1.0))
    block = dict(provenance or {})
    block.setdefault("created", datetime.datetime.now(datetime.UTC)
                     .strftime("%Y-%m-%dT%H:%M:%SZ"))
    block["source_scenario"] = source.name
    block["planned_entry"] = {"point_mm": [round(float(x) * 1e3, 6) for x in planned.point],
                              "direction": [round(float(x), 9) for x in planned.direction],
                              "roll_reference": [round(float(x), 9)
                                                 for x in planned.roll_reference]}
    block["entry_shift_mm"] = round(float(np.linalg.norm(anatomy_from_base[:3, 3]
                                                         - planned.point)) * 1e3, 4)
    block["entry_tilt_deg"] = round(float(np.degrees(np.arccos(cos_tilt))), 4)
    doc["entry"] = new_entry
    doc.pop(PROVENANCE_KEY, None)
    doc[PROVENANCE_KEY] = block
    name = str(doc.get("name", scen.name))
    if not name.endswith(REGISTERED_SUFFIX):
        doc["name"] = name + REGISTERED_SUFFIX
    text = ("# Written by 'tacter register --fiducials ... --scenario': the entry is the robot\n"
            "# base measured by the image registration (image_registration below); every\n"
            f"# other key as in {source.name}.\n"
            + yaml.safe_dump(doc, sort_keys=False, width=100, default_flow_style=None))
    reloaded = yaml.safe_load(text)                   # what the file will say, checked first
    registered = scenario_from_dict(reloaded, source=out)
    atomic_write(out, text)
    return out, registered, block


#: A scenario and a registration file's image block agree when their base <- image differ by
#: less than this, m and rad (rounding in the files is ~1e-9; any real re-registration moves
#: the result by tenths of a millimetre).
SAME_REGISTRATION = (1e-5, 1e-5)


def registration_mismatch(scenario_file: str | Path, image: dict | None,
                          registration_file: str | Path) -> str | None:
    """What is wrong between a scenario and the image block of the registration file a run
    uses, for a warning, or None: the file registered an image but the scenario is not
    registered (its entry is the planned one), or the scenario was registered with another
    image registration. A scenario registered while the file has no image block is fine
    (the tracker was re-registered alone).

    scenario_file : the scenario YAML. image : the registration file's ``image`` block
    (:class:`hardware.registration.Registration.image`, mm) or None.
    """
    if not image or "base_from_image_mm" not in image:
        return None
    doc = load_yaml_file(Path(scenario_file), ScenarioError, what="scenario file")
    prov = doc.get(PROVENANCE_KEY) if isinstance(doc, dict) else None
    if not isinstance(prov, dict) or "base_from_image_mm" not in prov:
        return (f"{registration_file} registers an image, but scenario {scenario_file} is not "
                "registered: its entry is the planned one, not the measured robot base; plan "
                f"on the scenario 'tacter register --scenario' writes "
                f"({default_output(scenario_file).name})")
    try:
        A = np.asarray(prov["base_from_image_mm"], float)
        B = np.asarray(image["base_from_image_mm"], float)
        shift = float(np.linalg.norm(A[:3, 3] - B[:3, 3])) * 1e-3
        c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
        turn = float(np.arccos(np.clip(c, -1.0, 1.0)))
    except (TypeError, ValueError, IndexError):
        return (f"scenario {scenario_file}: {PROVENANCE_KEY}.base_from_image_mm is not a 4x4 "
                "matrix; re-run tacter register --scenario")
    if shift > SAME_REGISTRATION[0] or turn > SAME_REGISTRATION[1]:
        return (f"scenario {scenario_file} was registered with another image registration "
                f"than {registration_file} (base <- image differs by {shift * 1e3:.2f} mm, "
                f"{np.degrees(turn):.2f} deg): re-run tacter register --scenario")
    return None
