#!/usr/bin/env python3
# Writes a copy of a glTF binary file (.glb) with edits to its JSON chunk,
# for the controls of the renderer comparisons (bench/run_gltf_mitsuba.sh):
# the binary chunk (meshes, images) is kept byte for byte.
#
#   tools/gltf_edit.py IN.glb OUT.glb [--set /json/pointer=JSON]... [--del /json/pointer]...
#
# e.g. --del /materials/1/emissiveTexture --set '/materials/1/emissiveFactor=[0.5,0.108,0.026]'
# Pointers are RFC 6901 (array indices as numbers); --set creates a missing
# last member, --del removes one that must exist.
import json, struct, sys


def split(ptr):
    if not ptr.startswith("/"):
        raise SystemExit(f"{ptr}: a JSON pointer starts with /")
    return [p.replace("~1", "/").replace("~0", "~") for p in ptr[1:].split("/")]


def parent(doc, parts):
    o = doc
    for p in parts[:-1]:
        o = o[int(p)] if isinstance(o, list) else o[p]
    last = parts[-1]
    return o, int(last) if isinstance(o, list) else last


def main():
    a = sys.argv[1:]
    if len(a) < 2:
        raise SystemExit(__doc__ or "usage: gltf_edit.py IN.glb OUT.glb [--set P=V] [--del P]")
    src, dst, ops = a[0], a[1], a[2:]
    b = open(src, "rb").read()
    magic, version, _ = struct.unpack_from("<III", b, 0)
    n, kind = struct.unpack_from("<II", b, 12)
    if magic != 0x46546C67 or version != 2 or kind != 0x4E4F534A:
        raise SystemExit(f"{src}: not a glTF 2.0 binary file with its JSON chunk first")
    doc = json.loads(b[20 : 20 + n])
    rest = b[20 + n :]
    i = 0
    while i < len(ops):
        if ops[i] == "--set" and i + 1 < len(ops):
            ptr, _, val = ops[i + 1].partition("=")
            o, k = parent(doc, split(ptr))
            o[k] = json.loads(val)
        elif ops[i] == "--del" and i + 1 < len(ops):
            o, k = parent(doc, split(ops[i + 1]))
            del o[k]
        else:
            raise SystemExit(f"unknown argument {ops[i]}")
        i += 2
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    out = struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(js) + len(rest)) + struct.pack("<II", len(js), 0x4E4F534A)
    open(dst, "wb").write(out + js + rest)


if __name__ == "__main__":
    main()
