"""A Mixamo-like animated FBX (ASCII FBX 7.4, cm, Y-up) written from a BVH take, for the FBX reader's tests: the
shared data's FBX files are a bind pose and two small non-humanoid rigs. Each joint gets a Maya-style PreRotation
(jointOrient), so that the reader must compose it as the FBX SDK does.

    write_fbx(motion, path)     # motion: a BVH read with its channels; its rig, rate and frames
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from dlord.formats.body.rotations import euler_to_matrix, local_rotation_matrices, matrix_to_euler

TICKS_PER_SECOND = 46186158000
_TIME_MODES = {24: 11, 25: 10, 30: 6, 60: 3, 120: 1}  # FBX TimeMode enum


def _numbers(values) -> str:
    return ",".join(f"{float(v):.9g}" for v in values)


def write_fbx(motion, path: Path, seed: int = 0) -> Path:
    skeleton, frames = motion.skeleton, motion.n_frames
    pre = np.random.default_rng(seed).uniform(-60, 60, (len(skeleton.names), 3))  # x, y, z degrees
    # FBX's Euler XYZ is R = Rz Ry Rx, and a node's rotation PreRotation @ Lcl Rotation.
    local = np.einsum("jba,tjbc->tjac", euler_to_matrix(pre[:, ::-1], "ZYX"),
                      local_rotation_matrices(skeleton, motion.rotations))
    euler = np.rad2deg(np.unwrap(np.deg2rad(matrix_to_euler(local, "ZYX")[..., ::-1]), axis=0))
    times = [round(k * TICKS_PER_SECOND / motion.fps) for k in range(frames)]
    ids = iter(range(1000, 10**9))
    objects, links, models = [], [], []

    def props(*lines):
        return "\t\tProperties70:  {\n" + "".join(f"\t\t\tP: {line}\n" for line in lines) + "\t\t}\n"

    for j, name in enumerate(skeleton.names):
        attribute, model = next(ids), next(ids)
        models.append(model)
        t, r = motion.translations[0, j], euler[0, j]
        objects.append(f'\tNodeAttribute: {attribute}, "NodeAttribute::{name}", "LimbNode" {{\n'
                       f'\t\tTypeFlags: "Skeleton"\n\t}}\n')
        objects.append(f'\tModel: {model}, "Model::{name}", "LimbNode" {{\n\t\tVersion: 232\n' + props(
            '"RotationActive", "bool", "", "",1', '"PreRotation", "Vector3D", "Vector", "",' + _numbers(pre[j]),
            '"Lcl Translation", "Lcl Translation", "", "A",' + _numbers(t),
            '"Lcl Rotation", "Lcl Rotation", "", "A",' + _numbers(r)) + "\t}\n")
        parent = skeleton.parents[j]
        links += [f'\tC: "OO",{attribute},{model}', f'\tC: "OO",{model},{models[parent] if parent >= 0 else 0}']
    stack, layer, stop = next(ids), next(ids), times[-1]
    objects.append(f'\tAnimationStack: {stack}, "AnimStack::mixamo.com", "" {{\n' + props(
        '"LocalStart", "KTime", "Time", "",0', f'"LocalStop", "KTime", "Time", "",{stop}') + "\t}\n")
    objects.append(f'\tAnimationLayer: {layer}, "AnimLayer::BaseLayer", "" {{\n\t}}\n')
    links.append(f'\tC: "OO",{layer},{stack}')
    key_times = ",".join(map(str, times))
    for j in range(len(skeleton.names)):
        for channel, values in (("Lcl Rotation", euler[:, j]), ("Lcl Translation", motion.translations[:, j])):
            node = next(ids)
            objects.append(f'\tAnimationCurveNode: {node}, "AnimCurveNode::{channel[4]}", "" {{\n' + props(
                *(f'"d|{axis}", "Number", "", "A",' + _numbers(values[0, k:k + 1]) for k, axis in enumerate("XYZ"))) + "\t}\n")
            links += [f'\tC: "OO",{node},{layer}', f'\tC: "OP",{node},{models[j]}, "{channel}"']
            for k, axis in enumerate("XYZ"):
                curve = next(ids)
                objects.append(f'\tAnimationCurve: {curve}, "AnimCurve::", "" {{\n\t\tDefault: 0\n\t\tKeyVer: 4008\n'
                               f'\t\tKeyTime: *{frames} {{\n\t\t\ta: {key_times}\n\t\t}}\n'
                               f'\t\tKeyValueFloat: *{frames} {{\n\t\t\ta: '
                               + _numbers(values[:, k]) + '\n\t\t}\n'
                               '\t\tKeyAttrFlags: *1 {\n\t\t\ta: 24836\n\t\t}\n'  # linear
                               '\t\tKeyAttrDataFloat: *4 {\n\t\t\ta: 0,0,255790911,0\n\t\t}\n'
                               f'\t\tKeyAttrRefCount: *1 {{\n\t\t\ta: {frames}\n\t\t}}\n\t}}\n')
                links.append(f'\tC: "OP",{curve},{node}, "d|{axis}"')
    settings = props('"UpAxis", "int", "Integer", "",1', '"UpAxisSign", "int", "Integer", "",1',
                     '"FrontAxis", "int", "Integer", "",2', '"FrontAxisSign", "int", "Integer", "",1',
                     '"CoordAxis", "int", "Integer", "",0', '"CoordAxisSign", "int", "Integer", "",1',
                     '"UnitScaleFactor", "double", "Number", "",1',
                     f'"TimeMode", "enum", "", "",{_TIME_MODES[round(motion.fps)]}')
    path.write_text("; FBX 7.4.0 project file\nFBXHeaderExtension:  {\n\tFBXHeaderVersion: 1003\n\tFBXVersion: 7400\n}\n"
                    f"GlobalSettings:  {{\n\tVersion: 1000\n{settings}}}\n"
                    "Objects:  {\n" + "".join(objects) + "}\nConnections:  {\n" + "\n".join(links) + "\n}\n")
    return path
