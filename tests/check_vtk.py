#!/usr/bin/python3
"""Validate and decode VTK XML PolyData (.vtp) and collection (.pvd) files.

    check_vtk.py FILE...   ->  JSON on stdout: {"FILE": {...}, ...}; exit 1 and a
                               message on stderr at the first invalid file.

Only the Python standard library: ParaView's readers are not needed to test psys's
export, so this checks the files against the VTK XML format itself (format
versions 0.1 / 1.0, appended raw data, UInt32 or UInt64 block headers, either byte
order): the XML must parse with xml.etree, every DataArray must be appended with
an offset at which a block of exactly its length starts, blocks may not overlap
or leave gaps, cell offsets must rise to the connectivity's length and
connectivity must index existing points.

A .vtp decodes to {"counts": {NumberOfPoints, ...}, "field_data", "point_data",
"points", "verts", "lines", "strips", "polys"}, each array as {"type",
"components", "values"}. Float values are given as the unsigned integers of their
bit patterns, so that a reader can compare them bit for bit (NaN and -0 included).
A .pvd decodes to {"datasets": [{"timestep", "file", "part", "group"}]} with
timestep as the text in the file; every listed file must exist.
"""

import json
import os
import re
import struct
import sys
import xml.etree.ElementTree as ET

# VTK type name -> struct code; floats read as same-size unsigned integers (bits).
TYPES = {
    "Int8": "b", "UInt8": "B", "Int16": "h", "UInt16": "H", "Int32": "i", "UInt32": "I",
    "Int64": "q", "UInt64": "Q", "Float32": "I", "Float64": "Q",
}
CELL_KINDS = [("Verts", "NumberOfVerts"), ("Lines", "NumberOfLines"),
              ("Strips", "NumberOfStrips"), ("Polys", "NumberOfPolys")]


class Invalid(Exception):
    pass


def require(cond, msg):
    if not cond:
        raise Invalid(msg)


def count_attr(elem, name):
    text = elem.get(name)
    require(text is not None, f"<{elem.tag}> has no {name}")
    require(re.fullmatch(r"[0-9]+", text) is not None, f"<{elem.tag}> {name}={text!r} is not a count")
    return int(text)


def split_appended(data):
    """The XML with the raw bytes taken out, and the raw bytes (after the '_')."""
    m = re.search(rb"<AppendedData\b([^>]*)>", data)
    if m is None:
        return data, None
    enc = re.search(rb'encoding="([^"]*)"', m.group(1))
    require(enc is not None and enc.group(1) == b"raw", "AppendedData encoding is not raw")
    us = m.end()
    while us < len(data) and data[us] in b" \t\r\n":
        us += 1
    require(us < len(data) and data[us:us + 1] == b"_", "AppendedData does not start with '_'")
    end = data.rfind(b"</AppendedData>")
    require(end > us, "no </AppendedData> after the data")
    return data[:us] + data[end:], data[us + 1:end]


class Blocks:
    """Reads appended blocks and checks that they tile the data section."""

    def __init__(self, raw, endian, header):
        self.raw, self.endian, self.header = raw, endian, header
        self.used = []  # (start, end) of every block read

    def read(self, offset, vtk_type, count, what):
        require(vtk_type in TYPES, f"{what}: unknown type {vtk_type}")
        code = TYPES[vtk_type]
        size = struct.calcsize(code)
        hsize = struct.calcsize(self.header)
        require(offset + hsize <= len(self.raw), f"{what}: offset {offset} beyond the data ({len(self.raw)} bytes)")
        (nbytes,) = struct.unpack_from(self.endian + self.header, self.raw, offset)
        require(nbytes == count * size,
                f"{what}: block holds {nbytes} bytes, expected {count} values of {size} bytes")
        start = offset + hsize
        require(start + nbytes <= len(self.raw), f"{what}: block runs past the end of the data")
        self.used.append((offset, start + nbytes))
        return list(struct.unpack_from(f"{self.endian}{count}{code}", self.raw, start))

    def check_tiling(self):
        pos = 0
        for start, end in sorted(self.used):
            require(start == pos, f"appended data: gap or overlap at byte {pos} (next block at {start})")
            pos = end
        rest = self.raw[pos:]
        require(rest.strip(b" \t\r\n") == b"", f"appended data: {len(rest)} bytes after the last block")


def read_array(elem, blocks, tuples, what):
    name = elem.get("Name")
    vtk_type = elem.get("type")
    comps = count_attr(elem, "NumberOfComponents") if elem.get("NumberOfComponents") else 1
    require(comps >= 1, f"{what}: NumberOfComponents must be positive")
    fmt = elem.get("format")
    require(fmt == "appended", f"{what}: format {fmt!r}, expected appended")
    if tuples is None:
        tuples = count_attr(elem, "NumberOfTuples")
    elif elem.get("NumberOfTuples") is not None:
        require(count_attr(elem, "NumberOfTuples") == tuples, f"{what}: NumberOfTuples differs from the count")
    values = blocks.read(count_attr(elem, "offset"), vtk_type, tuples * comps, what)
    return name, {"type": vtk_type, "components": comps, "values": values}


def read_named_arrays(section, blocks, tuples, what):
    out = {}
    if section is None:
        return out
    for elem in section:
        require(elem.tag == "DataArray", f"{what}: unexpected <{elem.tag}>")
        name = elem.get("Name")
        require(name, f"{what}: DataArray without Name")
        require(name not in out, f"{what}: two arrays named {name}")
        out[name] = read_array(elem, blocks, tuples, f"{what}/{name}")[1]
    for attr in ("Scalars", "Vectors"):
        active = section.get(attr)
        require(active is None or active in out, f"{what}: {attr}={active!r} names no array")
    return out


def check_vtp(path):
    with open(path, "rb") as f:
        data = f.read()
    xml, raw = split_appended(data)
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as e:
        raise Invalid(f"not XML: {e}")
    require(root.tag == "VTKFile" and root.get("type") == "PolyData", "root is not <VTKFile type=\"PolyData\">")
    version = root.get("version")
    require(version in ("0.1", "1.0"), f"version {version!r}")
    order = root.get("byte_order")
    require(order in ("LittleEndian", "BigEndian"), f"byte_order {order!r}")
    header_type = root.get("header_type", "UInt32")
    require(header_type in ("UInt32", "UInt64"), f"header_type {header_type!r}")
    require(version == "1.0" or header_type == "UInt32", "header_type needs version 1.0")
    require(root.get("compressor") is None, "compressed data are not checked here")
    require(raw is not None, "no AppendedData")
    blocks = Blocks(raw, "<" if order == "LittleEndian" else ">", TYPES[header_type])

    poly = root.find("PolyData")
    require(poly is not None and len(root.findall("PolyData")) == 1, "need exactly one <PolyData>")
    pieces = poly.findall("Piece")
    require(len(pieces) == 1, f"{len(pieces)} pieces, expected 1")
    piece = pieces[0]
    counts = {"NumberOfPoints": count_attr(piece, "NumberOfPoints")}
    for _, attr in CELL_KINDS:
        counts[attr] = count_attr(piece, attr) if piece.get(attr) is not None else 0
    n = counts["NumberOfPoints"]

    out = {"version": version, "byte_order": order, "header_type": header_type, "counts": counts}
    out["field_data"] = read_named_arrays(poly.find("FieldData"), blocks, None, "FieldData")
    out["point_data"] = read_named_arrays(piece.find("PointData"), blocks, n, "PointData")
    cell_data = read_named_arrays(piece.find("CellData"), blocks, sum(counts[a] for _, a in CELL_KINDS), "CellData")
    if cell_data:
        out["cell_data"] = cell_data

    points = piece.find("Points")
    require(points is not None and len(points) == 1, "<Points> must hold one DataArray")
    _, pts = read_array(points[0], blocks, n, "Points")
    require(pts["components"] == 3, "Points need 3 components")
    require(pts["type"] in ("Float32", "Float64"), "Points must be floats")
    out["points"] = pts

    for tag, attr in CELL_KINDS:
        cells = counts[attr]
        elem = piece.find(tag)
        if elem is None:
            require(cells == 0, f"{attr}={cells} but no <{tag}>")
            out[tag.lower()] = {"connectivity": [], "offsets": []}
            continue
        arrays = {a.get("Name"): a for a in elem.findall("DataArray")}
        require(set(arrays) == {"connectivity", "offsets"}, f"<{tag}> arrays {sorted(arrays)}")
        _, off = read_array(arrays["offsets"], blocks, cells, f"{tag}/offsets")
        offsets = off["values"]
        require(off["type"].startswith(("Int", "UInt")), f"{tag}/offsets must be integers")
        total = offsets[-1] if offsets else 0
        _, conn = read_array(arrays["connectivity"], blocks, total, f"{tag}/connectivity")
        require(conn["type"].startswith(("Int", "UInt")), f"{tag}/connectivity must be integers")
        prev = 0
        for k, o in enumerate(offsets):
            require(o > prev, f"{tag}: cell {k} ends at {o}, not after {prev}")
            prev = o
        for k, i in enumerate(conn["values"]):
            require(0 <= i < n, f"{tag}: connectivity[{k}] = {i} is not a point (of {n})")
        out[tag.lower()] = {"connectivity": conn["values"], "offsets": offsets}
    blocks.check_tiling()
    return out


def check_pvd(path):
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise Invalid(f"not XML: {e}")
    require(root.tag == "VTKFile" and root.get("type") == "Collection", "root is not <VTKFile type=\"Collection\">")
    coll = root.findall("Collection")
    require(len(coll) == 1, "need exactly one <Collection>")
    datasets = []
    for ds in coll[0]:
        require(ds.tag == "DataSet", f"unexpected <{ds.tag}> in <Collection>")
        timestep, file = ds.get("timestep"), ds.get("file")
        require(timestep is not None and file, "DataSet needs timestep and file")
        try:
            float(timestep)
        except ValueError:
            raise Invalid(f"timestep {timestep!r} is not a number")
        require(os.path.isfile(os.path.join(os.path.dirname(path), file)), f"{file}: listed but missing")
        datasets.append({"timestep": timestep, "file": file, "part": ds.get("part"), "group": ds.get("group")})
    return {"datasets": datasets}


def main(args):
    if not args:
        print(__doc__, file=sys.stderr)
        return 2
    result = {}
    for path in args:
        try:
            result[path] = check_pvd(path) if path.endswith(".pvd") else check_vtp(path)
        except (Invalid, OSError, struct.error) as e:
            print(f"{path}: {e}", file=sys.stderr)
            return 1
    sys.stdout.write(json.dumps(result))  # dumps: the C encoder, dump is pure Python
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
