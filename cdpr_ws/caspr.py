"""Import CASPR's spatial single-link models (docs/robot-file.md#importing-caspr-models).

CASPR (github darwinlau/CASPR, ``data/model_config/models/``) describes a robot in two
XML files: the bodies (``<bodies_system>``: links with a joint, mass, centre of mass,
inertia and joint ranges) and the cables (``<cables>``: cable sets of ``<cable_ideal>``
cables with force bounds and two attachments, one on the base, link 0, and one on the
platform, link 1). :func:`robot_from_caspr` reads one link and one cable set into a
:class:`~cdpr_ws.robot.Robot`; :func:`caspr_to_toml` writes it as a robot file with a
header that names the source files and the cable set.

What is read, and how:

* the link must be a ``SPATIAL_EULER_XYZ`` joint (6 DoF) whose parent is the base; its
  ``<parent><location>`` is the joint's origin in the base frame, and the exit points
  are written relative to it (so the robot's platform origin is CASPR's joint origin);
* ``mass`` [kg], ``com_location`` [m] (link frame), ``inertia`` [kg m^2] about the com
  (``ref="com"``) or about the joint origin (``ref="joint"``, moved to the com by the
  parallel-axis theorem), with CASPR's Ixy, Ixz, Iyz as the off-diagonal entries;
* ``q_min``/``q_max``: their positions (x, y, z) become the ``[workspace] box`` (the
  angles are CASPR's Euler XYZ and are not carried over);
* each cable's ``force_min``/``force_max`` [N] and its ``<attachment>`` locations:
  link 0 the exit point (base frame), link 1 the anchor (link frame; with
  ``attachment_reference="com"`` relative to the centre of mass);
* rotating pulleys (``<base_rotating_pulley>``), other joint types and more than one
  link are refused, naming the element: their conventions are not checked here.

Every error is a :class:`~cdpr_ws.errors.DataFileError` whose message names the file and
the element (``CAROCA_cables.xml: <cable_set id="original">/<cable_ideal name="3">/
<properties>/<force_max>: expected a number, got 'x'``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from .errors import DataFileError
from .robot import Robot

__all__ = ["caspr_to_toml", "robot_from_caspr"]

JOINT_TYPE = "SPATIAL_EULER_XYZ"
"""The one CASPR joint type imported: a free 6-DoF platform."""


def _parse(path: Path) -> ET.Element:
    try:
        text = path.read_bytes()
    except OSError as err:
        raise DataFileError(f"{path}: cannot read the file: {err.strerror or err}") from err
    try:
        return ET.fromstring(text)
    except ET.ParseError as err:
        line, col = err.position
        raise DataFileError(f"{path}: invalid XML at line {line}, column {col + 1}") from err


def _where(trail: list[str]) -> str:
    return "/".join(trail)


def _tag(el: ET.Element) -> str:
    keys = [k for k in ("num", "id", "name") if k in el.attrib]
    attrs = "".join(f' {k}="{el.attrib[k]}"' for k in keys)
    return f"<{el.tag}{attrs}>"


def _child(path: Path, el: ET.Element, name: str, trail: list[str]) -> ET.Element:
    found = el.find(name)
    if found is None:
        raise DataFileError(f"{path.name}: {_where([*trail, f'<{name}>'])}: missing")
    return found


def _numbers(path: Path, text: str | None, count: int, trail: list[str]) -> np.ndarray:
    parts = (text or "").split()
    what = "a finite number" if count == 1 else f"{count} finite numbers"
    try:
        values = np.array([float(v) for v in parts])
    except ValueError as err:
        raise DataFileError(f"{path.name}: {_where(trail)}: expected {what}, got {text!r}") from err
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise DataFileError(f"{path.name}: {_where(trail)}: expected {what}, got {text!r}")
    return values


def _number(path: Path, el: ET.Element, name: str, trail: list[str]) -> float:
    child = _child(path, el, name, trail)
    return float(_numbers(path, child.text, 1, [*trail, f"<{name}>"])[0])


def _link(path: Path) -> dict[str, Any]:
    """The one rigid link of a bodies file: mass, com, inertia (about the com), joint
    origin in the base frame, the position ranges of q_min/q_max, its name."""
    root = _parse(path)
    if root.tag != "bodies_system":
        raise DataFileError(f"{path.name}: <{root.tag}>: expected <bodies_system> (a bodies file)")
    trail = ["<bodies_system>"]
    links_el = _child(path, root, "links", trail)
    trail.append("<links>")
    links = links_el.findall("link_rigid")
    if len(links) != 1:
        raise DataFileError(
            f"{path.name}: {_where(trail)}: spatial single-link models only, found "
            f"{len(links)} <link_rigid>"
        )
    link = links[0]
    trail.append(_tag(link))
    joint = _child(path, link, "joint", trail)
    jtrail = [*trail, "<joint>"]
    jtype = joint.attrib.get("type")
    if jtype != JOINT_TYPE:
        raise DataFileError(
            f"{path.name}: {_where(jtrail)}: joint type {jtype!r} is not imported (only "
            f"{JOINT_TYPE}, a free 6-DoF platform)"
        )
    box = None
    if "q_min" in joint.attrib and "q_max" in joint.attrib:
        lo = _numbers(path, joint.attrib["q_min"], 6, [*jtrail, "@q_min"])
        hi = _numbers(path, joint.attrib["q_max"], 6, [*jtrail, "@q_max"])
        if np.any(lo[:3] >= hi[:3]):
            raise DataFileError(
                f"{path.name}: {_where(jtrail)}: q_min must be below q_max in x, y, z, got "
                f"{lo[:3].tolist()} and {hi[:3].tolist()}"
            )
        box = [float(v) for pair in zip(lo[:3], hi[:3], strict=True) for v in pair]
    phys = _child(path, link, "physical", trail)
    ptrail = [*trail, "<physical>"]
    mass = _number(path, phys, "mass", ptrail)
    com = _numbers(
        path, _child(path, phys, "com_location", ptrail).text, 3, [*ptrail, "<com_location>"]
    )
    inertia_el = _child(path, phys, "inertia", ptrail)
    itrail = [*ptrail, "<inertia>"]
    i = {
        k: _number(path, inertia_el, k, itrail) for k in ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")
    }
    inertia = np.array(
        [
            [i["Ixx"], i["Ixy"], i["Ixz"]],
            [i["Ixy"], i["Iyy"], i["Iyz"]],
            [i["Ixz"], i["Iyz"], i["Izz"]],
        ]
    )
    ref = inertia_el.attrib.get("ref", "com")
    if ref == "joint":  # parallel axis: I_com = I_joint - m (|c|^2 I - c c^T)
        inertia = inertia - mass * (float(com @ com) * np.eye(3) - np.outer(com, com))
    elif ref != "com":
        raise DataFileError(
            f"{path.name}: {_where(itrail)}: inertia ref {ref!r} is not 'com' or 'joint'"
        )
    parent = _child(path, link, "parent", trail)
    num = _child(path, parent, "num", [*trail, "<parent>"])
    if (num.text or "").strip() != "0":
        raise DataFileError(
            f"{path.name}: {_where([*trail, '<parent>', '<num>'])}: the link's parent must be "
            f"the base (0), got {num.text!r}"
        )
    loc = parent.find("location")
    origin = (
        np.zeros(3)
        if loc is None
        else _numbers(path, loc.text, 3, [*trail, "<parent>", "<location>"])
    )
    return {
        "name": link.attrib.get("name", ""),
        "mass": mass,
        "com": com,
        "inertia": inertia,
        "origin": origin,
        "box": box,
    }


def _cables(path: Path, cable_set: str | None) -> tuple[str, list[dict[str, Any]]]:
    """The cable set ``cable_set`` (default: the file's ``default_cable_set``): its id and
    per cable name, force_min, force_max [N], exit point (base frame) and anchor (link
    frame) [m], and whether the anchor is relative to the com."""
    root = _parse(path)
    if root.tag != "cables":
        raise DataFileError(f"{path.name}: <{root.tag}>: expected <cables> (a cables file)")
    sets = {el.attrib.get("id", ""): el for el in root.findall("cable_set")}
    wanted = cable_set if cable_set is not None else root.attrib.get("default_cable_set")
    if wanted not in sets:
        raise DataFileError(
            f"{path.name}: <cables>: no cable set {wanted!r}; available: "
            f"{', '.join(sorted(sets)) or 'none'}"
        )
    el = sets[wanted]
    trail = ["<cables>", _tag(el)]
    out = []
    for cable in el:
        ctrail = [*trail, _tag(cable)]
        if cable.tag != "cable_ideal":
            raise DataFileError(
                f"{path.name}: {_where(ctrail)}: only <cable_ideal> cables are imported"
            )
        props = _child(path, cable, "properties", ctrail)
        ptrail = [*ctrail, "<properties>"]
        f_min = _number(path, props, "force_min", ptrail)
        f_max = _number(path, props, "force_max", ptrail)
        atts = _child(path, cable, "attachments", ctrail)
        atrail = [*ctrail, "<attachments>"]
        ends: dict[int, np.ndarray] = {}
        for att in atts:
            if att.tag != "attachment":
                raise DataFileError(
                    f"{path.name}: {_where([*atrail, f'<{att.tag}>'])}: not imported (CASPR's "
                    "rotating pulleys and other attachments: their conventions are not "
                    "checked here); use a cable set of plain <attachment>s"
                )
            link = _child(path, att, "link", atrail)
            try:
                which = int((link.text or "").strip())
            except ValueError as err:
                raise DataFileError(
                    f"{path.name}: {_where([*atrail, '<attachment>', '<link>'])}: expected 0 "
                    f"or 1, got {link.text!r}"
                ) from err
            if which not in (0, 1) or which in ends:
                raise DataFileError(
                    f"{path.name}: {_where([*atrail, '<attachment>', '<link>'])}: expected one "
                    f"attachment on link 0 (base) and one on link 1 (platform), got {which}"
                )
            loc = _child(path, att, "location", [*atrail, "<attachment>"])
            ends[which] = _numbers(path, loc.text, 3, [*atrail, "<attachment>", "<location>"])
        if set(ends) != {0, 1}:
            raise DataFileError(
                f"{path.name}: {_where(atrail)}: expected one attachment on link 0 (base) "
                "and one on link 1 (platform)"
            )
        ref = cable.attrib.get("attachment_reference", "joint")
        if ref not in ("joint", "com"):
            raise DataFileError(
                f"{path.name}: {_where(ctrail)}: attachment_reference {ref!r} is not 'joint' "
                "or 'com'"
            )
        out.append(
            {
                "name": cable.attrib.get("name", str(len(out) + 1)),
                "t_min": f_min,
                "t_max": f_max,
                "a": ends[0],
                "b": ends[1],
                "com_ref": ref == "com",
            }
        )
    if not out:
        raise DataFileError(f"{path.name}: {_where(trail)}: no cables")
    return wanted, out


def _stem(path: Path) -> str:
    name = path.stem
    for tail in ("_bodies", "_cables"):
        if name.endswith(tail):
            name = name[: -len(tail)]
    return name.lower().replace(" ", "_") or "caspr"


def robot_from_caspr(
    bodies: str | Path, cables: str | Path, cable_set: str | None = None
) -> tuple[Robot, dict[str, Any]]:
    """The robot of a CASPR bodies file and cable set (module docstring).

    Args:
        bodies: the ``*_bodies.xml`` file; cables: the ``*_cables.xml`` file.
        cable_set: the ``<cable_set id>`` to read; None: the file's default.

    Returns:
        ``(robot, info)``: info holds ``bodies``, ``cables`` (the file names),
        ``cable_set``, ``link`` (its name) and ``origin`` (the joint origin, base frame
        [m], subtracted from the exit points).

    Raises:
        DataFileError: malformed XML or an element that is not imported; the message
            names the file and the element.
        RobotFileError: the numbers do not make a valid robot (names the source).
    """
    bodies, cables = Path(bodies), Path(cables)
    link = _link(bodies)
    set_id, rows = _cables(cables, cable_set)
    origin = link["origin"]
    a = [row["a"] - origin for row in rows]
    b = [row["b"] + (link["com"] if row["com_ref"] else 0.0) for row in rows]
    box = link["box"]
    if box is not None:
        box = [v - origin[k // 2] for k, v in enumerate(box)]
    source = f"{cables.name} (cable set {set_id!r}) + {bodies.name}"
    robot = Robot(
        name=_stem(bodies),
        a=a,
        b=b,
        mass=link["mass"],
        com=link["com"],
        inertia=link["inertia"],
        t_min=[row["t_min"] for row in rows],
        t_max=[row["t_max"] for row in rows],
        workspace_box=box,
        source=source,
    )
    info = {
        "bodies": bodies.name,
        "cables": cables.name,
        "cable_set": set_id,
        "link": link["name"],
        "origin": origin.tolist(),
        "cable_names": [row["name"] for row in rows],
    }
    return robot, info


def caspr_to_toml(robot: Robot, info: dict[str, Any]) -> str:
    """Robot-file text of an imported robot, with a header naming its sources."""
    names = ", ".join(f"{i + 1}: {n!r}" for i, n in enumerate(info["cable_names"]))
    shift = ""
    if any(v != 0.0 for v in info["origin"]):
        shift = (
            f"\n# The joint origin {info['origin']} m (base frame) is this file's origin: the "
            "exit points and the box are relative to it."
        )
    header = (
        "# Imported from CASPR's XML model by `cdpr-ws import caspr`\n"
        f"#   bodies: {info['bodies']} (link {info['link']!r})\n"
        f"#   cables: {info['cables']}, cable set {info['cable_set']!r}\n"
        f"# CASPR's cables, in order, are cables 1..{robot.m} here ({names}).\n"
        "# Taken: exit and anchor points, force bounds, mass, centre of mass, inertia, and\n"
        "# the position range of q_min/q_max as [workspace] box (not the angles). CASPR gives\n"
        "# no cable or drive properties: the [cable] values are cdpr_ws's defaults."
        f"{shift}\n"
        "# docs/robot-file.md#importing-caspr-models\n"
    )
    return header + robot.to_toml()
