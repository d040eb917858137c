#!/usr/bin/python3
"""Writes particle files with the real libraries (VTK, NumPy, h5py) for tests/formats/test_real_writers.cpp.

Usage: write_real_files.py GROUP IN.bin OUTDIR
  GROUP: vtk | vtk_appended | numpy | h5py.  IN.bin: N, then N float32 x, y, z, N int32 ids, N×3 float32 velocities,
  N float32 densities (little endian). Prints one written file name a line; exit 3 when the group's
  Python package is missing (the test then skips visibly).
"""
import os
import struct
import sys


def load(path):
    import numpy as np
    raw = open(path, "rb").read()
    n = struct.unpack("<q", raw[:8])[0]
    a = np.frombuffer(raw, dtype="<f4", count=3 * n, offset=8).reshape(n, 3)
    o = 8 + 12 * n
    ids = np.frombuffer(raw, dtype="<i4", count=n, offset=o)
    o += 4 * n
    vel = np.frombuffer(raw, dtype="<f4", count=3 * n, offset=o).reshape(n, 3)
    o += 12 * n
    rho = np.frombuffer(raw, dtype="<f4", count=n, offset=o)
    return a, ids, vel, rho


def vtk_dataset(kind, p, i, v, r, double=False):
    import numpy as np
    import vtk
    from vtk.util import numpy_support as ns
    pts = vtk.vtkPoints()
    pts.SetData(ns.numpy_to_vtk(np.ascontiguousarray(p, dtype=np.float64 if double else np.float32), deep=True))
    d = vtk.vtkPolyData() if kind == "vtp" else vtk.vtkUnstructuredGrid()
    d.SetPoints(pts)
    cells = vtk.vtkCellArray()
    for k in range(len(p)):
        cells.InsertNextCell(1)
        cells.InsertCellPoint(k)
    if kind == "vtp":
        d.SetVerts(cells)
    else:
        d.SetCells(vtk.VTK_VERTEX, cells)
    # Arrays added in an order unlike the reader's slots (density first).
    for name, arr in (("density", r), ("velocity", v), ("id", i)):
        a = ns.numpy_to_vtk(np.ascontiguousarray(arr), deep=True)
        a.SetName(name)
        d.GetPointData().AddArray(a)
    return d


def vtk_write(w, d, out, name, mode, comp, header64):
    w.SetFileName(os.path.join(out, name))
    w.SetInputData(d)
    if mode == "ascii":
        w.SetDataModeToAscii()
    elif mode == "binary":
        w.SetDataModeToBinary()
    else:
        w.SetDataModeToAppended()
        w.SetEncodeAppendedData(1 if mode == "appended_b64" else 0)
    if comp == "none":
        w.SetCompressorTypeToNone()
    elif comp == "zlib":
        w.SetCompressorTypeToZLib()
    elif comp == "lz4":
        w.SetCompressorTypeToLZ4()
    elif comp == "lzma":
        w.SetCompressorTypeToLZMA()
    if header64:
        w.SetHeaderTypeToUInt64()
    else:
        w.SetHeaderTypeToUInt32()
    if w.Write() != 1:
        raise SystemExit("VTK failed to write " + name)
    print(name)


def vtk_group(pos, ids, vel, rho, out):
    import vtk
    dataset = vtk_dataset

    def write(w, d, name, mode, comp, header64):
        vtk_write(w, d, out, name, mode, comp, header64)

    for kind in ("vtp", "vtu"):
        for mode in ("ascii", "binary", "appended_raw", "appended_b64"):
            for comp in (("none",) if mode == "ascii" else ("none", "zlib", "lz4", "lzma")):
                for h64 in ((False,) if mode == "ascii" else (False, True)):
                    for double in (False, True):
                        if double and (comp not in ("none", "zlib") or h64):
                            continue
                        w = vtk.vtkXMLPolyDataWriter() if kind == "vtp" else vtk.vtkXMLUnstructuredGridWriter()
                        name = "%s_%s_%s_%s%s.%s" % (kind, mode, comp, "h64" if h64 else "h32",
                                                     "_f64" if double else "", kind)
                        write(w, dataset(kind, pos, ids, vel, rho, double), name, mode, comp, h64)
        # Default settings, as a new user writes them.
        w = vtk.vtkXMLPolyDataWriter() if kind == "vtp" else vtk.vtkXMLUnstructuredGridWriter()
        w.SetFileName(os.path.join(out, "default." + kind))
        w.SetInputData(dataset(kind, pos, ids, vel, rho))
        w.Write()
        print("default." + kind)

    # .pvtu of 3 pieces, written by vtkXMLPUnstructuredGridWriter: a source that answers piece
    # requests delivers particles cuts[k]..cuts[k+1] as piece k.
    from vtkmodules.util.vtkAlgorithm import VTKPythonAlgorithmBase
    n = len(pos)
    cuts = [0, n // 3, (2 * n) // 3, n]

    class Pieces(VTKPythonAlgorithmBase):
        def __init__(self):
            VTKPythonAlgorithmBase.__init__(self, nInputPorts=0, nOutputPorts=1, outputType="vtkUnstructuredGrid")

        def RequestInformation(self, req, in_info, out_info):
            out_info.GetInformationObject(0).Set(vtk.vtkAlgorithm.CAN_HANDLE_PIECE_REQUEST(), 1)
            return 1

        def RequestData(self, req, in_info, out_info):
            o = out_info.GetInformationObject(0)
            k = o.Get(vtk.vtkStreamingDemandDrivenPipeline.UPDATE_PIECE_NUMBER())
            a, b = cuts[k], cuts[k + 1]
            vtk.vtkUnstructuredGrid.GetData(o).ShallowCopy(dataset("vtu", pos[a:b], ids[a:b], vel[a:b], rho[a:b]))
            return 1

    src = Pieces()
    w = vtk.vtkXMLPUnstructuredGridWriter()
    w.SetFileName(os.path.join(out, "par.pvtu"))
    w.SetNumberOfPieces(3)
    w.SetStartPiece(0)
    w.SetEndPiece(2)
    w.SetInputConnection(src.GetOutputPort())
    if w.Write() != 1:
        raise SystemExit("VTK failed to write par.pvtu")
    print("par.pvtu")

    # A .pvd time series the way ParaView writes it (vtkPVDWriter / "Save Data" of a series):
    # frame k holds the particles shifted by k*0.0 (same particles) at time 0.5*k.
    os.makedirs(os.path.join(out, "series"), exist_ok=True)
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian" header_type="UInt32">',
             '  <Collection>']
    for k in range(3):
        name = "series/series_%d.vtu" % k
        w = vtk.vtkXMLUnstructuredGridWriter()
        w.SetFileName(os.path.join(out, name))
        w.SetInputData(dataset("vtu", pos, ids, vel, rho))
        w.Write()
        lines.append('    <DataSet timestep="%s" group="" part="0" file="%s"/>' % (repr(0.5 * k), name))
    lines += ['  </Collection>', '</VTKFile>', '']
    open(os.path.join(out, "series.pvd"), "w").write("\n".join(lines))
    print("series.pvd")


def vtk_appended_group(pos, ids, vel, rho, out):
    """ball.vtp and ball.vtu: uncompressed appended raw data (UInt32 and UInt64 headers), the
    layout MPI ranks read disjoint ranges of (tests/cli/test_cli_shard.cpp)."""
    import vtk
    for kind, h64 in (("vtp", False), ("vtu", True)):
        w = vtk.vtkXMLPolyDataWriter() if kind == "vtp" else vtk.vtkXMLUnstructuredGridWriter()
        vtk_write(w, vtk_dataset(kind, pos, ids, vel, rho), out, "ball." + kind, "appended_raw", "none", h64)


def numpy_group(pos, ids, vel, rho, out):
    import numpy as np
    for dt in ("<f4", ">f4", "<f8", ">f8"):
        for order in ("C", "F"):
            name = "pos_%s_%s.npy" % (dt.replace("<", "le").replace(">", "be"), order)
            np.save(os.path.join(out, name), np.asarray(pos, dtype=dt, order=order))
            print(name)
    np.savez(os.path.join(out, "stored.npz"), pos=pos, id=ids, velocity=vel, density=rho)
    print("stored.npz")
    np.savez_compressed(os.path.join(out, "deflated.npz"), positions=np.asfortranarray(pos.astype("<f8")),
                        id=ids.astype("<i8"), velocity=vel, density=rho)
    print("deflated.npz")
    np.savez(os.path.join(out, "keyed.npz"), a=pos + 1.0, b=pos)
    print("keyed.npz")
    np.savez_compressed(os.path.join(out, "single.npz"), coords=pos)
    print("single.npz")


def h5py_group(pos, ids, vel, rho, out):
    import h5py
    import numpy as np
    # H5Part's layout: Step#N groups of 1-D x, y, z (+ id, vx, vy, vz, density), as H5Part writes it.
    with h5py.File(os.path.join(out, "sim.h5part"), "w") as f:
        for k in range(3):
            g = f.create_group("Step#%d" % k)
            g.attrs["TimeValue"] = 0.5 * k
            for j, c in enumerate("xyz"):
                g.create_dataset(c, data=np.ascontiguousarray(pos[:, j]))
            g.create_dataset("id", data=ids.astype(np.int64))
            for j, c in enumerate(("vx", "vy", "vz")):
                g.create_dataset(c, data=np.ascontiguousarray(vel[:, j]))
            g.create_dataset("density", data=rho)
    print("sim.h5part")
    with h5py.File(os.path.join(out, "plain.h5"), "w") as f:
        f.create_dataset("positions", data=pos)  # contiguous float32
        f.create_dataset("particles/pos64", data=pos.astype(">f8"), chunks=(min(100, len(pos)), 3), compression="gzip")
    print("plain.h5")


def main():
    group, src, out = sys.argv[1:4]
    try:
        import numpy  # noqa: F401
        if group in ("vtk", "vtk_appended"):
            import vtk  # noqa: F401
        if group == "h5py":
            import h5py  # noqa: F401
    except ImportError as e:
        sys.stderr.write("missing Python package: %s\n" % e)
        sys.exit(3)
    pos, ids, vel, rho = load(src)
    {"vtk": vtk_group, "vtk_appended": vtk_appended_group, "numpy": numpy_group, "h5py": h5py_group}[group](pos, ids, vel, rho, out)


if __name__ == "__main__":
    main()
