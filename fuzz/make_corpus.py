#!/usr/bin/env python3
"""fuzz/make_corpus.py — regenerates the committed seed corpora under fuzz/corpus/<target>/:
a few tiny, valid (and some near-valid) inputs per target, a few KB per target in all.
The chunk_load seed (the fixed tetrahedron chunk of fuzz_seed_chunk.h) is written by the built
target itself: SURFSTREAM_FUZZ_WRITE_SEED=<file> build/fuzz/fuzz_chunk_load -runs=0.
The vdb_points seeds (OpenVDB files) are written by OpenVDB itself:
fuzz/build.sh make_vdb_corpus && build/fuzz/make_vdb_corpus fuzz/corpus/vdb_points."""
import base64, gzip, json, os, struct, sys, zlib

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "corpus")
PTS = [(0.0, 0.0, 0.0), (0.01, 0.0, 0.0), (0.0, 0.01, 0.005), (0.25, -0.5, 1.0e-3)]
IDS = [0, 1, 2, 7]
VEL = [(0.1, 0.2, 0.3), (0.0, 0.0, 0.0), (-1.0, 0.5, 2.0), (3.0, -3.0, 0.0)]
RHO = [1000.0, 998.5, 1001.25, 990.0]


def put(target, name, data):
    d = os.path.join(ROOT, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)


def ply():
    hdr = "ply\nformat {}\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n"
    put("ply", "ascii.ply", hdr.format("ascii 1.0", 3) + "property int id\nend_header\n" +
        "".join(f"{p[0]} {p[1]} {p[2]} {i}\n" for p, i in zip(PTS[:3], IDS)))
    body = b"".join(struct.pack("<fffi", *p, i) for p, i in zip(PTS, IDS))
    put("ply", "le.ply", (hdr.format("binary_little_endian 1.0", 4) + "property int id\nend_header\n").encode() + body)
    be = ("ply\nformat binary_big_endian 1.0\nelement face 1\nproperty list uchar int vertex_indices\n"
          "element vertex 2\nproperty double x\nproperty double y\nproperty double z\nproperty float density\n"
          "end_header\n").encode()
    be += struct.pack(">Biii", 3, 0, 1, 0) + b"".join(struct.pack(">dddf", *p, r) for p, r in zip(PTS[:2], RHO))
    put("ply", "be.ply", be)


def xyz():
    put("xyz", "f32.xyz", b"".join(struct.pack("<fff", *p) for p in PTS))  # first byte even: float32
    put("xyz", "f64.xyz", b"\x01" + struct.pack("<ddd", *PTS[1])[1:] + struct.pack("<ddd", *PTS[2]))


def bgeo():
    def make(n, extra=False):
        b = b"BgeoV" + struct.pack(">i", 5)
        attrs = [("id", 1, 1), ("velocity", 3, 5), ("density", 1, 0)]
        if extra:
            attrs.insert(0, ("mass", 1, 0))
        b += struct.pack(">8i", n, 0, 0, 0, len(attrs), 0, 0, 0)
        for name, comps, typ in attrs:
            b += struct.pack(">h", len(name)) + name.encode() + struct.pack(">Hi", comps, typ)
            b += struct.pack(">" + "i" * comps, *([0] * comps))
        for i in range(n):
            b += struct.pack(">4f", *PTS[i], 1.0)
            if extra:
                b += struct.pack(">f", 0.5)
            b += struct.pack(">i3ff", IDS[i], *VEL[i], RHO[i])
        return b + b"\x00\xff"
    put("bgeo", "plain.bgeo", make(3))
    put("bgeo", "extra.bgeo", make(2, True))
    put("bgeo", "gz.bgeo", gzip.compress(make(4), mtime=0))


def vtk_legacy():
    pts = PTS[:3]
    a = ("# vtk DataFile Version 3.0\nseed\nASCII\nDATASET POLYDATA\nPOINTS 3 float\n" +
         " ".join(f"{c}" for p in pts for c in p) + "\nVERTICES 3 6\n1 0 1 1 1 2\nPOINT_DATA 3\n"
         "SCALARS id int 1\nLOOKUP_TABLE default\n0 1 2\nVECTORS velocity float\n" +
         " ".join(f"{c}" for v in VEL[:3] for c in v) + "\nFIELD FieldData 1\ndensity 1 3 float\n" +
         " ".join(str(r) for r in RHO[:3]) + "\n")
    put("vtk_legacy", "ascii.vtk", a)
    b = b"# vtk DataFile Version 4.1\nseed\nBINARY\nDATASET UNSTRUCTURED_GRID\nPOINTS 2 double\n"
    b += b"".join(struct.pack(">ddd", *p) for p in PTS[:2]) + b"\nCELLS 2 4\n"
    b += struct.pack(">4i", 1, 0, 1, 1) + b"\nCELL_TYPES 2\n" + struct.pack(">2i", 1, 1)
    b += b"\nPOINT_DATA 2\nSCALARS density float 1\nLOOKUP_TABLE default\n" + struct.pack(">2f", *RHO[:2]) + b"\n"
    put("vtk_legacy", "binary.vtk", b)
    v5 = ("# vtk DataFile Version 5.1\nseed\nASCII\nDATASET POLYDATA\nPOINTS 2 float\n0 0 0 1 2 3\n"
          "METADATA\nINFORMATION 0\n\nVERTICES 3 2\nOFFSETS vtktypeint64\n0 1 2\nCONNECTIVITY vtktypeint64\n0 1\n")
    put("vtk_legacy", "v5.vtk", v5)


def vtk_xml():
    pts = PTS[:3]
    def xml(dataset, fmt_points, appended=""):
        cells = ("<Cells><DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">0 1 2</DataArray>"
                 "<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">1 2 3</DataArray>"
                 "<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">1 1 1</DataArray></Cells>"
                 if dataset == "UnstructuredGrid" else "<Verts></Verts>")
        return ("<?xml version=\"1.0\"?>\n<VTKFile type=\"%s\" version=\"1.0\" byte_order=\"LittleEndian\" "
                "header_type=\"UInt32\">\n<%s><Piece NumberOfPoints=\"3\" NumberOfCells=\"3\">\n"
                "<PointData><DataArray type=\"Int32\" Name=\"id\" format=\"ascii\">0 1 2</DataArray>"
                "<DataArray type=\"Float32\" Name=\"velocity\" NumberOfComponents=\"3\" format=\"ascii\">%s"
                "</DataArray><DataArray type=\"Float64\" Name=\"density\" format=\"ascii\">%s</DataArray>"
                "</PointData>\n<Points>%s</Points>%s</Piece></%s>%s</VTKFile>\n" % (
                    dataset, dataset, " ".join(str(c) for v in VEL[:3] for c in v),
                    " ".join(str(r) for r in RHO[:3]), fmt_points, cells, dataset, appended))
    ascii_pts = ("<DataArray type=\"Float32\" NumberOfComponents=\"3\" format=\"ascii\">%s</DataArray>" %
                 " ".join(str(c) for p in pts for c in p))
    put("vtk_xml", "ascii.vtu", xml("UnstructuredGrid", ascii_pts))
    raw = b"".join(struct.pack("<fff", *p) for p in pts)
    b64 = base64.b64encode(struct.pack("<I", len(raw)) + raw).decode()
    put("vtk_xml", "binary.vtp", xml("PolyData",
        "<DataArray type=\"Float32\" NumberOfComponents=\"3\" format=\"binary\">%s</DataArray>" % b64))
    comp = zlib.compress(raw)
    hdr = base64.b64encode(struct.pack("<4I", 1, len(raw), len(raw), len(comp))).decode()
    zl = xml("UnstructuredGrid", "<DataArray type=\"Float32\" NumberOfComponents=\"3\" format=\"binary\">%s%s"
             "</DataArray>" % (hdr, base64.b64encode(comp).decode())).replace(
        "header_type=\"UInt32\"", "header_type=\"UInt32\" compressor=\"vtkZLibDataCompressor\"")
    put("vtk_xml", "zlib.vtu", zl)
    app = xml("UnstructuredGrid", "<DataArray type=\"Float32\" NumberOfComponents=\"3\" format=\"appended\" "
              "offset=\"0\"/>", "<AppendedData encoding=\"raw\">_" + "@" * 0 + "</AppendedData>")
    app = app.encode().replace(b"_</AppendedData>", b"_" + struct.pack("<I", len(raw)) + raw + b"</AppendedData>")
    put("vtk_xml", "appended.vtu", app)


def csv():
    put("csv", "header.csv", "x,y,z,id,vx,vy,vz,density\n" + "".join(
        f"{p[0]},{p[1]},{p[2]},{i},{v[0]},{v[1]},{v[2]},{r}\n" for p, i, v, r in zip(PTS, IDS, VEL, RHO)))
    put("csv", "plain.txt", "# comment\n0 0 0\n\n1.5e-3\t2\t3\n")
    put("csv", "paraview.csv", "\"Points:0\";\"Points:1\";\"Points:2\";\"rho\"\n1;2;3;4\n5;6;7;8\n")


def manifest():
    chunk = {"brick": [0, 0, 0], "file": "frames/000000/b_0_0_0.drc", "vertices": 4, "triangles": 4,
             "bytes": 120, "bbox": [[0, 0, 0], [1, 1, 1]], "xxh64": "0123456789abcdef"}
    q = {"origin": [0, 0, 0], "range": 1.0, "bits": 10, "step": 0.0009765625}
    m = {"format": "surfstream-mesh-cache", "version": 1, "units": "m", "up_axis": "z", "fps": 24,
         "lattice": {"anchor": [0, 0, 0], "dx": 0.25}, "brick_cells": 32, "method": "zb05",
         "parameters": {"r": 0.01}, "quantization": q,
         "frames": [{"index": 0, "source": "a.ply", "complete": True, "particles": 10,
                     "dropped_outside_clip": 0, "dropped_invalid": 0, "chunks": [chunk],
                     "empty_bricks": [[1, 0, 0]]}]}
    put("manifest", "guess.json", json.dumps(m))
    put("manifest", "empty_frames.json", json.dumps({**m, "frames": []}))


def draco_header():
    put("draco_header", "short", b"DRACO\x02")
    put("draco_header", "version1", b"DRACO\x01\x03\x01\x01\x00\x00" + b"\x00" * 16)
    put("draco_header", "pointcloud", b"DRACO\x02\x02\x00\x01\x00\x00" + b"\x00" * 16)
    put("draco_header", "magic", b"DRACQ\x02\x02\x01\x01\x00\x00" + b"\x00" * 16)


if __name__ == "__main__":
    for f in (ply, xyz, bgeo, vtk_legacy, vtk_xml, csv, manifest, draco_header):
        f()
    print("fuzz/make_corpus.py: wrote", ROOT, file=sys.stderr)
