"""Import a segmentation as a scenario folder (``tacter scenario import``, issue 18).

Sources:

- a 3D Slicer segmentation (``.seg.nrrd``): segment names and SNOMED CT terms
  (``SegmentN_Tags: ...TerminologyEntry:...~SCT^code^meaning~...``);
- a folder of per-structure NIfTI masks as TotalSegmentator writes them
  (``nasal_cavity_right.nii.gz``, ``internal_carotid_artery_left.nii.gz``, ...);
- plus, optionally, a CT volume (``ct=``, NIfTI in HU): the airway is the air below a HU
  threshold (default -400 HU) connected to the entry point (6-connected), kept within the
  other structures' box grown by :data:`CT_AIR_PAD_MM` (the air around the face is not
  airway: the ``approach`` region stands for it), written as ``labels/airway_ct.nii.gz``.

Names (then SNOMED codes) map to roles (:data:`ROLE_WORDS`; ``roles=`` overrides); the entry
and targets come from a 3D Slicer markups file (``.mrk.json``, LPS or RAS control points:
the one labelled ``entry`` or ``nostril`` is the entry, the others are targets). Orientation
checks (anatomy frame RAS): the nostril must be anterior-inferior of the sella/target, the
carotids lateral of the midline with the left one on the left; a likely left/right flip or a
file without orientation in its header gives a warning. The folder (label maps copied in,
``scenario.yaml``, the robot file) is written next to the destination, checked with
:func:`~tacter_ctrl.anatomy.scenario.load_scenario` and moved into place in one rename.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tacter_ctrl.anatomy.errors import ScenarioError

__all__ = ["ROLE_WORDS", "SNOMED_ROLES", "ImportResult", "import_scenario", "role_for"]

#: Words in a structure name -> role, tried in this order (first match wins).
ROLE_WORDS = (
    ("target_region", ("ostium",)),
    ("critical", ("carotid", "optic", "chiasm", "pituitary", "basilar", "artery", "nerve",
                  "vein", "sinus_cavernous", "cavernous", "brainstem", "brain")),
    ("free_space", ("nasal_cavity", "airway", "nasopharynx", "vestibule", "sphenoid_sinus",
                    "maxillary_sinus", "ethmoid_air", "air", "lumen")),
    ("wall", ("septum", "turbinate", "concha", "bone", "skull", "ethmoid", "sphenoid",
              "vomer", "palate", "mucosa", "wall")),
)
#: SNOMED CT concept ids -> role (used when the name says nothing).
SNOMED_ROLES = {
    "279549004": "free_space",  # nasal cavity structure
    "24999009": "free_space",   # sphenoid sinus structure
    "86117002": "critical",     # internal carotid artery structure
    "18234004": "critical",     # optic nerve structure
    "56329008": "critical",     # pituitary gland structure
    "55233005": "critical",     # optic chiasm structure
    "59011009": "critical",     # basilar artery structure
    "54066008": "wall",         # nasal septum structure
    "6553002": "wall",          # nasal turbinate structure
}
_ENTRY_LABELS = ("entry", "nostril", "naris", "columella")
#: Default air threshold of a CT import, HU (air -1000, fat -100, mucosa ~ +40).
CT_AIR_HU = -400.0
#: Growth of the other structures' box that bounds the CT's airway, mm.
CT_AIR_PAD_MM = 10.0
_SKIP_WORDS = ("skin", "body", "face", "background")
_SCT = re.compile(r"SCT\^(\d+)\^")


@dataclass
class ImportResult:
    """What an import wrote.

    Attributes
    ----------
    path : Path — the scenario file.
    structures : dict[str, str] — structure name -> role.
    skipped : list of str — segments with no role (named in ``warnings``).
    warnings : list of str — orientation and naming problems, for people.
    approach : dict
        How the approach region was made: ``source`` (``"default"`` or what it was cut from:
        ``"skin 'skin'"``, ``"CT air below -400 HU"``) and, when derived,
        ``clear_length_mm`` (the entry line's free length out of the patient),
        ``narrowest_mm`` / ``narrowest_at_mm`` (least distance from the entry line to the
        region's edge over the checked shaft, and where, out from the entry).
    """

    path: Path
    structures: dict = field(default_factory=dict)
    skipped: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    approach: dict = field(default_factory=dict)


def role_for(name: str, snomed: str | None = None) -> str | None:
    """Role of a structure from its name (words of :data:`ROLE_WORDS`), else its SNOMED CT
    code; None when neither says (and for skin / body outlines)."""
    low = name.lower().replace(" ", "_").replace("-", "_")
    if any(w in low for w in _SKIP_WORDS):
        return None
    for role, words in ROLE_WORDS:
        if any(w in low for w in words):
            return role
    return SNOMED_ROLES.get(str(snomed)) if snomed is not None else None


def _slug(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_]+", "_", name.strip()).strip("_").lower()
    return s or "structure"


# ----------------------------------------------------------------------------- sources
@dataclass
class _Segment:
    name: str
    map_name: str
    value: int
    layer: int
    snomed: str | None
    centroid: np.ndarray   # RAS mm
    #: () -> (mask (I, J, K) bool, voxel -> RAS mm affine (4, 4)): the voxels, read again
    load: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None


def _nrrd_segments(path: Path, warnings: list) -> tuple[list[_Segment], dict]:
    import nrrd

    from tacter_ctrl.anatomy import io_volume

    header = nrrd.read_header(str(path))
    if "space" not in header:
        warnings.append(f"{path.name}: no 'space' in the NRRD header: orientation assumed "
                        "LPS; check left/right")
    vol = io_volume.read_seg_nrrd(path)
    tags = {}
    i = 0
    while f"Segment{i}_Name" in header or f"Segment{i}_ID" in header:
        name = str(header.get(f"Segment{i}_Name", header.get(f"Segment{i}_ID")))
        codes = _SCT.findall(str(header.get(f"Segment{i}_Tags", "")))
        # Slicer's terminology entry: category code first, then the type code
        tags[name] = codes[1] if len(codes) > 1 else (codes[0] if codes else None)
        i += 1
    ras = vol.affine if vol.space == "RAS" else np.diag([-1.0, -1.0, 1.0, 1.0]) @ vol.affine
    segs = []
    for name, (layer, value) in vol.segments.items():
        c = _centroid_ras(vol.labels[layer] == value, vol.affine, vol.space)
        segs.append(_Segment(name, "seg", value, layer, tags.get(name), c,
                             lambda layer=layer, value=value: (vol.labels[layer] == value, ras)))
    return segs, {"seg": path}


def _nifti_folder_segments(folder: Path, warnings: list) -> tuple[list[_Segment], dict]:
    import nibabel as nib

    files = sorted(p for p in folder.iterdir()
                   if p.name.endswith((".nii.gz", ".nii")) and p.is_file())
    if not files:
        raise ScenarioError(str(folder), "", "no .nii / .nii.gz files in the folder: give a "
                            "TotalSegmentator output folder or a .seg.nrrd file")
    segs, maps = [], {}
    for p in files:
        name = p.name[:-7] if p.name.endswith(".nii.gz") else p.name[:-4]
        img = nib.load(str(p))
        q, s = int(img.header["qform_code"]), int(img.header["sform_code"])
        if q == 0 and s == 0:
            warnings.append(f"{p.name}: no orientation in the NIfTI header (qform_code and "
                            "sform_code 0): left/right cannot be trusted")
        data = np.asarray(img.dataobj)
        if data.ndim == 4 and data.shape[3] == 1:
            data = data[..., 0]
        mask = data > 0
        if not mask.any():
            warnings.append(f"{p.name}: empty mask, skipped")
            continue
        key = _slug(name)
        maps[key] = p
        aff = np.asarray(img.affine, float)
        segs.append(_Segment(name, key, 1, 0, None, _centroid_ras(mask, aff, "RAS"),
                             lambda p=p: _nifti_mask(p)))
    return segs, maps


def _nifti_mask(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import nibabel as nib

    img = nib.load(str(path))
    data = np.asarray(img.dataobj)
    return (data[..., 0] if data.ndim == 4 else data) > 0, np.asarray(img.affine, float)


def _ct_airway(ct: Path, entry: np.ndarray, segs: list[_Segment], hu: float,
               out_file: Path, warnings: list) -> _Segment:
    """The airway of a CT: air below ``hu`` connected to the entry (RAS mm), written as a
    uint8 NIfTI mask; bounded by the other structures' box grown by CT_AIR_PAD_MM."""
    import nibabel as nib
    from scipy import ndimage

    img = nib.load(str(ct))
    vol = np.asarray(img.dataobj, dtype=np.float32)
    if vol.ndim != 3:
        raise ScenarioError(str(ct), "", f"expected a 3-D CT volume, got shape {vol.shape}")
    aff = np.asarray(img.affine, float)
    air = vol < hu
    if segs:
        cs = np.array([s.centroid for s in segs])
        lo, hi = cs.min(0) - 40.0 - CT_AIR_PAD_MM, cs.max(0) + 40.0 + CT_AIR_PAD_MM
        lo = np.minimum(lo, entry - CT_AIR_PAD_MM)
        hi = np.maximum(hi, entry + CT_AIR_PAD_MM)
        ijk = np.indices(vol.shape, dtype=np.float32).reshape(3, -1).T
        w = ijk @ aff[:3, :3].T.astype(np.float32) + aff[:3, 3].astype(np.float32)
        air &= np.all((w >= lo) & (w <= hi), axis=1).reshape(vol.shape)
    seed = np.rint(np.linalg.inv(aff)[:3, :3] @ entry + np.linalg.inv(aff)[:3, 3]).astype(int)
    if np.any(seed < 0) or np.any(seed >= vol.shape) or not air[tuple(seed)]:
        raise ScenarioError(str(ct), "", f"the entry point {np.round(entry, 1).tolist()} mm is "
                            f"not in air below {hu:g} HU in the CT: move the markup into the "
                            "nostril or give --hu")
    comp, _ = ndimage.label(air)
    mask = comp == comp[tuple(seed)]
    _save_mask(mask, aff, out_file)
    warnings.append(f"{ct.name}: airway = {int(mask.sum())} voxels below {hu:g} HU connected "
                    "to the entry")
    return _Segment("airway_ct", "airway_ct", 1, 0, None, _centroid_ras(mask, aff, "RAS"),
                    lambda: _nifti_mask(out_file))


def _save_mask(mask: np.ndarray, affine: np.ndarray, path: Path) -> None:
    """A bool mask as a uint8 NIfTI label map (voxel -> RAS mm ``affine``)."""
    import nibabel as nib

    out = nib.Nifti1Image(mask.astype(np.uint8), affine)
    out.set_qform(affine, code=1)
    out.set_sform(affine, code=1)
    nib.save(out, str(path))


def _centroid_ras(mask: np.ndarray, affine: np.ndarray, space: str) -> np.ndarray:
    idx = np.argwhere(mask[:: 2, :: 2, :: 2]) * 2.0   # every 8th voxel is plenty
    c = idx.mean(0) @ affine[:3, :3].T + affine[:3, 3]
    return c * np.array([-1.0, -1.0, 1.0]) if space == "LPS" else c


# ---------------------------------------------------------------------------- markups
def read_markups(path: str | Path) -> dict[str, np.ndarray]:
    """Control points of a 3D Slicer markups file (``.mrk.json``): label -> (3,) RAS mm."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        out = {}
        for m in doc["markups"]:
            lps = str(m.get("coordinateSystem", "LPS")).upper() == "LPS"
            for k, cp in enumerate(m["controlPoints"]):
                p = np.asarray(cp["position"], float)
                if p.shape != (3,) or not np.all(np.isfinite(p)):
                    raise ValueError(f"control point {k} position {cp['position']!r}")
                out[str(cp.get("label") or f"F-{k + 1}")] = \
                    p * np.array([-1.0, -1.0, 1.0]) if lps else p
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ScenarioError(str(path), "markups", f"not a 3D Slicer markups file ({exc}): "
                            "export the points with Slicer's 'Save' as .mrk.json") from exc
    if not out:
        raise ScenarioError(str(path), "markups", "no control points")
    return out


# --------------------------------------------------------------------------- checks
def orientation_warnings(segs: list[_Segment], entry: np.ndarray,
                         targets: dict[str, np.ndarray]) -> list[str]:
    """Plausibility of the anatomy frame (RAS): nostril anterior-inferior of the sella (or the
    first target), carotids lateral with the left one at smaller x."""
    out = []
    sella = next((p for k, p in targets.items() if "sella" in k.lower()), None)
    if sella is None:
        pit = next((s.centroid for s in segs if "pituitary" in s.name.lower()), None)
        sella = pit if pit is not None else next(iter(targets.values()), None)
    if sella is not None:
        if not (entry[1] > sella[1] and entry[2] < sella[2]):
            out.append(f"the nostril {np.round(entry, 1).tolist()} mm is not anterior-inferior "
                       f"of the sella {np.round(sella, 1).tolist()} mm (RAS): the volume may "
                       "be flipped or its header wrong")
    left = [s.centroid for s in segs if "carotid" in s.name.lower() and
            re.search(r"(^|_)(left|l)($|_)", s.name.lower())]
    right = [s.centroid for s in segs if "carotid" in s.name.lower() and
             re.search(r"(^|_)(right|r)($|_)", s.name.lower())]
    if left and right:
        xl, xr = float(np.mean([c[0] for c in left])), float(np.mean([c[0] for c in right]))
        if xl > xr:
            out.append(f"likely left/right flip: the left carotid (x {xl:.1f} mm) lies right "
                       f"of the right one (x {xr:.1f} mm) in RAS; check the file's header "
                       "(LPS vs RAS) or the segment names")
        mid = entry[0]
        if not (min(xl, xr) < mid < max(xl, xr)):
            out.append(f"the carotids (x {xl:.1f}, {xr:.1f} mm) are not on both sides of the "
                       f"nostril (x {mid:.1f} mm)")
    return out


# --------------------------------------------------------------------------- approach
#: Segment name words of the patient's outline (skin / body / face): the tissue the approach
#: region in front of the nostril is cut from.
OUTLINE_WORDS = ("skin", "body", "face")


def _voxel_lookup(mask: np.ndarray, affine_mm: np.ndarray, what: str):
    """points (n, 3) m -> (n,) bool: in a True voxel (nearest; beyond the volume False)."""
    from tacter_ctrl.anatomy.voxel_sdf import VoxelMask

    a = np.array(affine_mm, float)
    a[:3, :] *= 1e-3
    try:
        return VoxelMask(np.asarray(mask, bool), a, what).contains
    except ValueError as exc:
        raise ScenarioError(what, "", str(exc)) from exc


def _approach(entry_doc: dict, segs: list[_Segment], chosen: dict, ct: Path | None, hu: float,
              out_file: Path, warnings: list) -> tuple[dict | None, dict]:
    """The approach region cut from the skin / body segments and the CT's tissue
    (:func:`~tacter_ctrl.anatomy.approach.derive_approach`), written to ``out_file``.

    Returns the scenario's structure entry (None: keep the default ``approach:`` block) and
    the report (:attr:`ImportResult.approach`)."""
    from tacter_ctrl.anatomy.approach import SHAFT_CHECKED, derive_approach
    from tacter_ctrl.anatomy.clearance import SHAFT_RADIUS
    from tacter_ctrl.anatomy.scenario import (
        APPROACH_DEFAULTS_MM,
        APPROACH_NAME,
        DEFAULT_MARGIN_MM,
        _entry,
    )

    outline = [sg for sg in segs if any(w in sg.name.lower() for w in OUTLINE_WORDS)
               and sg.load is not None]
    d = APPROACH_DEFAULTS_MM
    default = (f"the default cylinder on the entry line ({d['length_mm']:g} mm out, "
               f"{d['radius_mm']:g} mm radius)")
    if not outline and ct is None:
        warnings.append(f"no skin or body segment (a name with {', '.join(OUTLINE_WORDS)}) and "
                        f"no --ct: the approach region in front of the nostril is {default}, "
                        "not checked against the face; add the skin segment or the CT")
        return None, {"source": "default"}
    tissue = [_voxel_lookup(*sg.load(), sg.name) for sg in outline]
    names = [sg.name for sg in outline]
    if ct is not None:
        import nibabel as nib

        img = nib.load(str(ct))
        tissue.append(_voxel_lookup(np.asarray(img.dataobj) >= hu, img.affine, str(ct)))
        names.append(f"CT at or above {hu:g} HU")
    lumens = [_voxel_lookup(*sg.load(), sg.name) for sg in segs
              if chosen.get(_slug(sg.name)) == "free_space" and sg.load is not None]

    def blocked(p: np.ndarray) -> np.ndarray:
        b = np.zeros(len(p), bool)
        for f in tissue:
            b |= f(p)
        for f in lumens:        # where the segmentation says airway, it is air
            b &= ~f(p)
        return b

    entry = _entry(entry_doc, "markups")
    what = " and ".join(f"'{n}'" if not n.startswith("CT") else n for n in names)
    region = derive_approach(entry.base_pose(0.0, 0.0), blocked, length=d["length_mm"] * 1e-3,
                             depth=d["depth_mm"] * 1e-3, radius=d["radius_mm"] * 1e-3)
    if region is None:
        warnings.append(f"the entry point {np.round(entry.point * 1e3, 1).tolist()} mm and the "
                        f"1 mm in front of it lie in {what}: the approach region is {default}; "
                        "move the entry markup into the nostril")
        return None, {"source": "default"}
    if APPROACH_NAME in chosen:
        raise ScenarioError(APPROACH_NAME, "", f"a segment is called {APPROACH_NAME!r}, the name "
                            f"of the derived approach region: give --role {APPROACH_NAME}=skip "
                            "or rename it")
    aff = np.array(region.affine)
    aff[:3, :] *= 1e3
    _save_mask(region.mask, aff, out_file)
    report = {"source": what, "clear_length_mm": round(region.clear_length * 1e3, 2),
              "narrowest_mm": round(region.narrowest * 1e3, 2),
              "narrowest_at_mm": round(region.narrowest_at * 1e3, 2)}
    if region.clear_length < SHAFT_CHECKED:
        warnings.append(f"{what} crosses the entry line {region.clear_length * 1e3:.1f} mm in "
                        "front of the entry: a straight shaft passes through the face there "
                        f"(the planner checks {SHAFT_CHECKED * 1e3:g} mm); check the entry markup "
                        "and the insertion direction")
    need = SHAFT_RADIUS + DEFAULT_MARGIN_MM["free_space"] * 1e-3
    if region.narrowest < need:
        warnings.append(f"the approach region is {region.narrowest * 1e3:.2f} mm from the entry "
                        f"line {region.narrowest_at * 1e3:.1f} mm in front of the entry: the "
                        f"shaft needs {need * 1e3:.2f} mm (radius + margin); a straight "
                        "insertion will not pass")
    struct = {"name": APPROACH_NAME, "role": "free_space", "label_map": APPROACH_NAME,
              "label": 1,
              "description": f"free space in front of the nostril: {default} less {what}, "
                             "connected to the entry (derived by tacter scenario import)"}
    return struct, report


# ---------------------------------------------------------------------------- import
def import_scenario(source: str | Path | None, output: str | Path, *, markups: str | Path,
                    name: str | None = None, roles: dict | None = None,
                    robot: str | Path | None = None, force: bool = False,
                    ct: str | Path | None = None, hu: float = CT_AIR_HU) -> ImportResult:
    """Write a scenario folder from a segmentation and/or a CT volume.

    Parameters
    ----------
    source : ``.seg.nrrd`` file, a folder of per-structure NIfTI masks, or None (CT only)
    output : folder to create (refused if it exists, unless ``force``)
    markups : 3D Slicer ``.mrk.json`` with the entry (label ``entry``/``nostril``) and targets
    name : scenario name (default: the output folder's name)
    roles : structure name -> role, overriding the name/SNOMED mapping (role ``skip`` drops)
    robot : robot file (default: the shipped ``scenarios/robots/tacter.yaml``), copied in
    force : replace an existing output folder
    ct : CT volume (NIfTI, HU) whose air connected to the entry becomes the airway
    hu : air threshold, HU

    Returns
    -------
    ImportResult

    Raises
    ------
    ScenarioError : unreadable input, no free space or no entry, or a scenario that does not
        load (the output folder is then left untouched).
    """
    work = Path(tempfile.mkdtemp(prefix=".tacter-import."))
    try:
        return _import(source, output, markups=markups, name=name, roles=roles, robot=robot,
                       force=force, ct=ct, hu=hu, work=work)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _structures(segs: list[_Segment], roles: dict) -> tuple[list, dict, list]:
    """Scenario structure entries, name -> role, and the skipped segment names."""
    structures, chosen, skipped = [], {}, []
    for sg in segs:
        role = roles.get(sg.name, role_for(sg.name, sg.snomed))
        if role in (None, "skip"):
            skipped.append(sg.name)
            continue
        sname = _slug(sg.name)
        d = {"name": sname, "role": role, "label_map": sg.map_name, "label": int(sg.value)}
        if sg.layer:
            d.pop("label")
            d["segment"] = sg.name
        if sg.snomed:
            d["snomed"] = str(sg.snomed)
        structures.append(d)
        chosen[sname] = role
    return structures, chosen, skipped


def _write_folder(doc: dict, maps: dict, robot_src: Path, output: Path) -> None:
    """Build the folder beside ``output``, load it, rename it into place."""
    import yaml

    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{output.name}.", dir=output.parent))
    try:
        (tmp / "labels").mkdir()
        for p in maps.values():
            shutil.copy2(p, tmp / "labels" / Path(p).name)
        shutil.copy2(robot_src, tmp / robot_src.name)
        (tmp / "scenario.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
        from tacter_ctrl.anatomy.scenario import load_scenario

        load_scenario(tmp / "scenario.yaml")          # refuse what would not load
        if output.exists():                           # force: swap, then drop the old one
            old = output.with_name(f".{output.name}.old")
            os.replace(output, old)
            os.replace(tmp, output)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, output)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _import(source, output, *, markups, name, roles, robot, force, ct, hu,
            work) -> ImportResult:
    """:func:`import_scenario` (``work``: a temporary folder for derived label maps)."""

    source = Path(source) if source is not None else None
    output = Path(output)
    if source is None and ct is None:
        raise ScenarioError(str(output), "", "nothing to import: give a segmentation and/or "
                            "a CT volume")
    if output.exists() and not force:
        raise ScenarioError(str(output), "", "output folder exists: choose another or pass "
                            "--force to replace it")
    warnings: list[str] = []
    if source is None:
        segs, maps = [], {}
    elif source.is_dir():
        segs, maps = _nifti_folder_segments(source, warnings)
    elif source.name.lower().endswith(".nrrd"):
        segs, maps = _nrrd_segments(source, warnings)
    else:
        raise ScenarioError(str(source), "", "unsupported source: give a .seg.nrrd file or a "
                            "folder of per-structure .nii.gz masks")
    points = read_markups(markups)
    entry_key = next((k for k in points if k.lower() in _ENTRY_LABELS), next(iter(points)))
    entry = points.pop(entry_key)
    if ct is not None:
        ct_file = work / "airway_ct.nii.gz"
        segs = [*segs, _ct_airway(Path(ct), entry, segs, float(hu), ct_file, warnings)]
        maps = {**maps, "airway_ct": ct_file}
        roles = {"airway_ct": "free_space", **dict(roles or {})}
    if not points:
        raise ScenarioError(str(markups), "markups", "only an entry point: add at least one "
                            "target control point (e.g. 'sella')")
    structures, chosen, skipped = _structures(segs, dict(roles or {}))
    if skipped:
        warnings.append(f"no role for {', '.join(skipped)}: skipped (give --role NAME=ROLE)")
    if "free_space" not in chosen.values():
        raise ScenarioError(str(source), "", "no free-space structure (airway, nasal cavity, "
                            "sinus) among the segments: name one or give --role NAME=free_space")
    warnings += orientation_warnings(segs, entry, points)
    first = next(iter(points.values()))
    direction = first - entry
    if np.linalg.norm(direction) < 1e-6:
        raise ScenarioError(str(markups), "markups", "entry and first target coincide")
    direction = direction / np.linalg.norm(direction)
    up = np.array([0.0, 0.0, 1.0]) if abs(direction[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    robot_src = Path(robot) if robot is not None else \
        Path(__file__).resolve().parents[2] / "scenarios" / "robots" / "tacter.yaml"
    entry_doc = {"point_mm": [round(float(x), 3) for x in entry],
                 "direction": [round(float(x), 6) for x in direction],
                 "roll_reference": [float(x) for x in up], "insertion_mm": [0.0, 45.0]}
    approach, approach_report = _approach(entry_doc, segs, chosen,
                                          Path(ct) if ct is not None else None, float(hu),
                                          work / "approach.nii.gz", warnings)
    if approach is not None:
        structures = [*structures, approach]
        chosen = {**chosen, approach["name"]: "free_space"}
        maps = {**maps, approach["name"]: work / "approach.nii.gz"}
    doc = {
        "name": name or output.name, "units": "mm", "coordinates": "RAS",
        "description": "imported from "
                       + " and ".join(str(Path(p).name) for p in (source, ct) if p is not None)
                       + " by tacter scenario import",
        "robot": robot_src.name,
        "label_maps": {k: {"file": f"labels/{Path(p).name}"} for k, p in maps.items()},
        "structures": structures,
        "entry": entry_doc,
        "targets": [{"name": _slug(k), "point_mm": [round(float(x), 3) for x in p]}
                    for k, p in points.items()],
    }
    if approach is None:
        # segmentations stop at the skin: free space for the shaft in front of the nostril
        doc["approach"] = {"length_mm": 40.0, "depth_mm": 5.0, "radius_mm": 5.0}
    _write_folder(doc, maps, robot_src, output)
    return ImportResult(output / "scenario.yaml", chosen, skipped, warnings, approach_report)
