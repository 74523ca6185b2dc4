# amaranth: UnusedElaboratable=no
# (designs built here only for their numbers are never elaborated; see verify)
"""Test-vector folders: the exported hardware, its stimulus and expected outputs, a testbench, a manifest.

:func:`build_vectors` makes the folder in memory (:class:`VectorFolder`: file name -> bytes and the
manifest); :func:`write_vectors` writes it, atomically (:func:`emdfx_base.atomic.atomic_dir`;
``manifest.json`` last)::

    dut.v              the design in an AXI4-Stream-named top (hdl.axis_top.AXISTop), from
                       amaranth.back.verilog; module emdfx_<pipeline>
    dut_cosim.v        the same design with its on-chip frame stores unbanked (one memory per
                       store, ``banked_stores=False``: the same words on every clock, no block-RAM
                       banks), what run_verilator.sh simulates by default; only when the stores
                       are on chip and it differs from dut.v (COSIM_FILE)
    tb.v               self-checking Verilog-2005 testbench (testvectors.testbench)
    stimulus.hex       input beats, one word per line, $readmemh (packing in the // header)
    expected.hex       expected output beats (the integer model), same form
    stimulus.coe / expected.coe   the same words as Xilinx .coe
    stimulus.mif / expected.mif   the same words as Intel .mif
    stimulus.bin / expected.bin   the same words raw (ceil(bits/8) bytes each, MSB first), for
                       the Verilator testbench's fast $fread load
    vectors.npz        frames (T, H, W) uint8, every expected field as int64 (T', h, w),
                       stimulus_words / expected_words as (n, L) uint32 limbs (limb 0 = bits 0..31)
    config.toml        the integer-model config
    run_verilator.sh   build + run with Verilator 5 (testvectors.verilator)
    run_iverilog.sh    build + run with Icarus Verilog
    test_dut.py        cocotb 2.x testbench with cocotbext-axi source/sink (testvectors/cocotb_test_dut.py)
    run_cocotb.py      builds dut.v with Verilator and runs test_dut.py (testvectors/cocotb_runner.py)
    manifest.json      pipeline, geometry, frame counts, latency, external stores ({} when on
                       chip, else name -> word width and depth), config, packings, sha256 of every file

The pipelines (config class, hardware, integer model) come from the registry, :mod:`pipelines`.
:func:`verify` re-checks a folder against its manifest.
"""

import hashlib
import importlib.resources
import io
import json
import os
import tomllib
from typing import NamedTuple

import numpy as np
from amaranth.hdl import Shape

import pipelines
from emdfx_base.clip import check_clip
from emdfx_base.errors import InputError, ParameterError

from . import export
from .testbench import render_testbench
from .export import COSIM_FILE
from .verilator import SCRIPT as VERILATOR_SCRIPT

__all__ = ["build_design", "build_vectors", "write_vectors", "VectorFolder", "verify", "rebuild", "expected_arrays",
           "IVERILOG_SCRIPT", "MANIFEST_VERSION", "BUILD_PRODUCTS", "COSIM_FILE"]

MANIFEST_VERSION = 1


def _out_geometry(dut):
    """``(width, height)`` of an output frame."""
    return getattr(dut, "out_width", dut.width), getattr(dut, "out_height", dut.height)


def _out_frames(dut, frames):
    """Output frames for ``frames`` input frames (pixelEMD 26: one fewer)."""
    return frames - getattr(dut, "frame_delay", 0)

IVERILOG_SCRIPT = r"""#!/bin/sh
# Build tb.v + dut.v with Icarus Verilog and run the self-checking testbench (exit 0 = PASS).
# Arguments are passed to the simulation as plusargs: +seed=N +stall_in=N +stall_out=N +timeout=N.
set -e
cd "$(dirname "$0")"
IVERILOG="${IVERILOG:-iverilog}"
VVP="${VVP:-vvp}"
"$IVERILOG" -g2005 -o tb.vvp -s tb tb.v dut.v
# The testbench ends with $finish either way under Icarus: PASS decides the exit status.
"$VVP" -n tb.vvp "$@" | tee iverilog.log
grep -q '^PASS' iverilog.log
"""


#: The cocotb testbench and its runner: folder file -> module file of this package (copied as they are;
#: both read manifest.json at run time).
COCOTB_FILES = {"test_dut.py": "cocotb_test_dut.py", "run_cocotb.py": "cocotb_runner.py"}


def _module_name(pipeline):
    """``emdfx_<name>`` with every character that is not a Verilog identifier's an underscore."""
    return "emdfx_" + "".join(c if c.isalnum() else "_" for c in pipeline)


def build_design(pipeline, config, width, height, external_stores=False, banked_stores=True):
    """The design's hardware for ``config`` at ``width x height`` (errors as ParameterError);
    ``external_stores``: its frame stores as ports (:class:`hdl.frame_store.FrameStorePort`);
    ``banked_stores=False``: on-chip stores of one memory each (:data:`COSIM_FILE`).

    ``pipeline`` is a pipeline or a combined design of the registry (:data:`pipelines.DESIGNS`);
    a combined design takes a tuple of configs, one per part (None: the defaults).
    """
    p = pipelines.get_design(pipeline, "pipeline")
    configs = _configs(p, config)
    for part, c in zip(_parts(p), configs):
        c.check_frame(width, height)
    options = {"external_stores": external_stores, "banked_stores": banked_stores}
    if isinstance(p, pipelines.CombinedDesign):
        return p.hardware(*configs, width, height, **options)
    return p.hardware(configs[0], width, height, **options)


def expected_arrays(pipeline, dut, result, frames):
    """Expected output fields ``{name: int64 (T', h, w)}`` from the integer-model ``result``."""
    n = _out_frames(dut, frames)
    return {name: np.asarray(getattr(result, name))[:n].astype(np.int64) for name, _ in dut.result_layout}


def _overflow_word(dut, result):
    """Integer value of the expected sticky ``overflow`` bits (stages with a non-zero model counter)."""
    word = 0
    for name, field in dut.overflow.shape():
        word |= int(result.overflow.get(name, 0) > 0) << field.offset
    return word


def _raster_bits(frames, height, width):
    k = np.arange(frames * height * width)
    return (k % (height * width) == 0).astype(np.int64), (k % width == width - 1).astype(np.int64)


def _sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _timeout(n_in, frames, flush, stall):
    # Every input beat plus every flush beat, slowed by gaps and back-pressure, with margin.
    work = n_in + (frames + 2) * (flush + 64)
    return int(4 * work / max(1e-3, (1 - stall)) ** 2) + 100_000


class VectorFolder(NamedTuple):
    """An export in memory: what :func:`write_vectors` puts in the folder.

    Attributes
    ----------
    files : dict of str to bytes
        File name -> content, in write order, ``manifest.json`` last.
    executable : frozenset of str
        The files written with mode 0o755 (the run scripts).
    manifest : dict
        ``manifest.json`` as a dict (its ``files`` entry: sha256 and size of every other file).
    """

    files: dict
    executable: frozenset
    manifest: dict


def _parts(p):
    """The pipelines of a registry design: itself, or a combined design's parts."""
    return p.parts if isinstance(p, pipelines.CombinedDesign) else (p,)


def _configs(p, config):
    """One config per part of ``p`` (``config``: a config, a tuple of them, or None for the defaults)."""
    parts = _parts(p)
    if config is None:
        return tuple(q.config_class.default() for q in parts)
    configs = tuple(config) if isinstance(config, (tuple, list)) else (config,)
    if len(configs) != len(parts) or not all(isinstance(c, q.config_class) for c, q in zip(configs, parts)):
        want = ", ".join(q.config_class.__name__ for q in parts)
        got = ", ".join(type(c).__name__ for c in configs)
        raise ParameterError(f"{p.name}: config must be {'(' + want + ')' if len(parts) > 1 else 'a ' + want}, got {got}")
    return configs


class _Stream(NamedTuple):
    """One output stream of an export: its AXI names, its pipeline, config and (sub)design."""

    out: object          # hdl.axis_top.OutputStream
    pipeline: object     # pipelines.Pipeline
    config: object
    design: object       # the design whose result the stream carries (the top, or one half)

    @property
    def expected(self):
        """File stem of its expected words: ``expected`` or ``expected_<key>``."""
        return f"expected{self.out.suffix}"

    @property
    def config_file(self):
        return f"config{self.out.suffix}.toml"


def _streams(p, dut, top, configs):
    """The :class:`_Stream` of every output of ``top`` (an :class:`AXISTop` of ``dut``)."""
    parts = _parts(p)
    if len(top.outputs) == 1:
        return [_Stream(top.outputs[0], parts[0], configs[0], dut)]
    halves = list(dut.halves.values())
    return [_Stream(o, q, c, h) for o, q, c, h in zip(top.outputs, parts, configs, halves, strict=True)]


def _describe(pipeline, configs, width, height, frames, external_stores):
    """The design, its AXI top, its streams, and the manifest entries they determine (no model run)."""
    from hdl.axis_top import AXISTop

    p = pipelines.get_design(pipeline, "pipeline")
    dut = build_design(pipeline, tuple(configs), width, height, external_stores=external_stores)
    top = AXISTop(dut)
    streams = _streams(p, dut, top, configs)
    stores = {name: {"width": Shape.cast(sig.shape).width, "depth": sig.depth} for name, sig in top.stores.items()}
    records = []
    for st in streams:
        d = st.design
        out_w, out_h = _out_geometry(d)
        t_out = _out_frames(d, frames)
        pack = export.packing_of(d.result_layout, top.tdata_outs[st.out.prefix])
        records.append({
            "key": st.out.key, "pipeline": st.pipeline.name, "port": st.out.prefix, "status": st.out.status,
            "overflow": st.out.overflow, "expected": st.expected, "config": st.config_file,
            "width": out_w, "height": out_h, "frames": t_out, "beats": t_out * out_w * out_h,
            "fields": [f.name for f in pack.fields], "latency": d.latency, "flush": d.flush,
            "frame_delay": frames - t_out,
            "overflow_fields": [n for n, _ in d.overflow.shape()] if st.out.overflow else [],
            "packing": pack.to_dict(),
        })
    desc = {
        "module": _module_name(pipeline),
        "latency": max(r["latency"] for r in records),
        "flush": max(r["flush"] for r in records),
        "external_stores": stores,
        "frame_delay": max(r["frame_delay"] for r in records),
        "streams": records,
    }
    if len(records) == 1:
        r = records[0]
        desc["output"] = {k: r[k] for k in ("width", "height", "frames", "beats", "fields")}
    return dut, top, streams, desc


def build_vectors(pipeline, frames, config=None, *, stall=0.0, seed=1, source=None, external_stores=False):
    """The vector folder of ``frames`` in memory (:class:`VectorFolder`); nothing is written.

    Parameters as :func:`write_vectors`, which writes this description to disk.
    """
    p = pipelines.get_design(pipeline, "pipeline")
    configs = _configs(p, config)
    frames = check_clip(frames, allow_float=False, name="frames")
    if frames.dtype != np.uint8:
        raise InputError(f"frames: expected uint8 grey levels, got {frames.dtype}")
    if not 0.0 <= stall < 1.0:
        raise ParameterError(f"stall must be in [0, 1), got {stall}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**31:
        raise ParameterError(f"seed must be an integer in [0, 2**31), got {seed!r}")
    T, H, W = frames.shape
    dut, top, streams, desc = _describe(pipeline, configs, W, H, T, bool(external_stores))
    module = desc["module"]

    in_pack = export.packing_of(8, top.tdata_in, name="pixel")
    sof_i, eol_i = _raster_bits(T, H, W)
    stim_words = export.pack(in_pack, {"pixel": frames.reshape(-1)}, sof_i, eol_i)
    n_in = stim_words.shape[0]
    timeout = _timeout(n_in, T, desc["flush"], stall)
    files, npz_arrays, tb_outputs = {}, {}, []
    words = [("stimulus", in_pack, stim_words, f"{pipeline} input, {T} frames of {W}x{H}")]
    for st, rec in zip(streams, desc["streams"]):
        result = st.pipeline.int_model(frames, st.config)
        want = expected_arrays(st.pipeline.name, st.design, result, T)
        pack = export.packing_of(st.design.result_layout, top.tdata_outs[st.out.prefix])
        sof_o, eol_o = _raster_bits(rec["frames"], rec["height"], rec["width"])
        exp_words = export.pack(pack, {k: v.reshape(-1) for k, v in want.items()}, sof_o, eol_o)
        rec["expected_overflow"] = _overflow_word(st.design, result) if st.out.overflow else 0
        what = "" if not st.out.key else f" ({st.out.key}: {st.pipeline.name})"
        words.append((st.expected, pack, exp_words, f"{pipeline}{what} expected output (integer model), "
                                                     f"{rec['frames']} frames of {rec['width']}x{rec['height']}"))
        npz_arrays.update({f"{st.expected}_words": exp_words, **{f"{st.expected}_{k}": v for k, v in want.items()}})
        tb_outputs.append(dict(key=st.out.key, prefix=st.out.prefix, status=st.out.status, overflow=st.out.overflow,
                               n_out=exp_words.shape[0], frames_out=rec["frames"], packing=pack, out_w=rec["width"],
                               out_h=rec["height"],
                               status_bits=Shape.cast(getattr(top, st.out.status).shape()).width,
                               overflow_bits=Shape.cast(getattr(top, st.out.overflow).shape()).width
                               if st.out.overflow else 0,
                               expect_overflow=rec["expected_overflow"]))
    files["dut.v"] = export.design_verilog(top, module, store_depth=W * H).encode()
    if not external_stores:
        from hdl.axis_top import AXISTop

        # The co-simulation's design: the same config, its stores unbanked (one memory each
        # instead of up to 378 banks that Verilator evaluates on every cycle).
        cosim = AXISTop(build_design(pipeline, configs, W, H, banked_stores=False))
        text = export.design_verilog(cosim, module, store_depth=W * H).encode()
        if text != files["dut.v"]:
            files[COSIM_FILE] = text
    files["tb.v"] = render_testbench(dut=module, pipeline=pipeline, n_in=n_in, in_packing=in_pack, seed=seed,
                                     stall=stall, timeout=timeout, drain=2 * desc["flush"] + 64,
                                     stores=desc["external_stores"], outputs=tb_outputs).encode()
    for kind, pack, kind_words, what in words:
        files[f"{kind}.hex"] = export.hex_text(pack, kind_words, f"emdfx {kind}: {what}").encode()
        files[f"{kind}.coe"] = export.coe_text(pack, kind_words, f"emdfx {kind}: {what}").encode()
        files[f"{kind}.mif"] = export.mif_text(pack, kind_words, f"emdfx {kind}: {what}").encode()
        files[f"{kind}.bin"] = export.bin_bytes(pack, kind_words)  # written after the .hex: not older
    npz = io.BytesIO()
    np.savez(npz, frames=frames, stimulus_words=stim_words, **npz_arrays)
    files["vectors.npz"] = npz.getvalue()
    toml_texts = {st.config_file: st.config.to_toml() for st in streams}
    for name, text in toml_texts.items():
        files[name] = text.encode()
    files["run_verilator.sh"] = VERILATOR_SCRIPT.encode()
    files["run_iverilog.sh"] = IVERILOG_SCRIPT.encode()
    for name, source_file in COCOTB_FILES.items():
        files[name] = importlib.resources.files(__package__).joinpath(source_file).read_bytes()

    single = len(streams) == 1
    configs_doc = {st.out.key: tomllib.loads(toml_texts[st.config_file]) for st in streams}
    manifest = {
        "emdfx_vectors": MANIFEST_VERSION,
        "pipeline": pipeline,
        "module": module,
        "source": source,
        "input": {"width": W, "height": H, "frames": T, "beats": n_in},
        **({"output": desc["output"]} if single else {}),
        "latency": desc["latency"],
        "flush": desc["flush"],
        "external_stores": desc["external_stores"],
        "frame_delay": desc["frame_delay"],
        "streams": desc["streams"],
        "testbench": {"seed": int(seed), "stall": stall, "timeout_cycles": timeout, "expected_status": 0,
                      **({"expected_overflow": desc["streams"][0]["expected_overflow"],
                          "overflow_fields": desc["streams"][0]["overflow_fields"]} if single else {})},
        "config": configs_doc[""] if single else configs_doc,
        "packing": {
            "stimulus": in_pack.to_dict(),
            **({"expected": desc["streams"][0]["packing"]} if single else {}),
            "files": {"hex": "$readmemh, one word per line, // header comments",
                      "coe": "Xilinx memory_initialization_vector, radix 16",
                      "mif": "Intel MIF, WIDTH = word_bits, hex address and data",
                      "bin": "raw words for $fread, ceil(word_bits/8) bytes each, most significant first",
                      "npz": "frames uint8 (T,H,W); <expected>_<field> int64 (T',h,w); "
                             "<kind>_words uint32 (n, ceil(word_bits/32)), limb 0 = bits 31:0"},
        },
        "files": {name: {"sha256": hashlib.sha256(files[name]).hexdigest(), "bytes": len(files[name])}
                  for name in sorted(files)},
    }
    files["manifest.json"] = (json.dumps(manifest, indent=2) + "\n").encode()
    return VectorFolder(files, frozenset(("run_verilator.sh", "run_iverilog.sh", *COCOTB_FILES)), manifest)


def write_vectors(out, pipeline, frames, config=None, *, stall=0.0, seed=1, source=None, external_stores=False):
    """Write the vector folder ``out`` (module docstring); returns the manifest dict.

    The content is :func:`build_vectors`'; this writes it atomically, ``manifest.json`` last.

    Parameters
    ----------
    out : path
        Output folder (created; an earlier export there is replaced as a whole; on failure nothing of
        this run is left in it).
    pipeline : {"pixel-emd", "estmd"}
    frames : ndarray, uint8, (T, H, W)
    config : PixelEMDConfig or ESTMDConfig, optional
        Default: the pipeline's default config.
    stall : float
        Default input-gap and output back-pressure probability of the testbench, in [0, 1).
    seed : int
        Default LFSR seed of the testbench (non-negative).
    source : str, optional
        Where the frames came from (recorded in the manifest).
    external_stores : bool
        Build the design with its frame stores as ports of ``dut.v`` (names
        ``<store>_read_addr`` ..., :class:`hdl.axis_top.AXISTop`) instead of on chip; ``tb.v``
        then connects each to a memory model with the port's timing
        (:class:`hdl.frame_store.FrameStorePort`).
    """
    folder = build_vectors(pipeline, frames, config, stall=stall, seed=seed, source=source,
                           external_stores=external_stores)
    _write_folder(out, folder)
    return folder.manifest


def _write_folder(out, folder):
    """Write a :class:`VectorFolder` into ``out`` atomically, in its file order (manifest last)."""
    from emdfx_base.atomic import atomic_dir

    with atomic_dir(out, last=("manifest.json",)) as stage:
        for name, content in folder.files.items():
            path = os.path.join(stage, name)
            with open(path, "wb") as fh:
                fh.write(content)
            if name in folder.executable:
                os.chmod(path, 0o755)


def _count_words(path):
    return len(export.read_hex(path))


def verify(folder):
    """Problems found in a vector folder, as a list of messages naming the file (empty: all good).

    Checks that the manifest parses and lists every file of the export, that every listed file
    exists with its size and sha256, and that the content agrees with the manifest: the config
    (``config.toml`` = the manifest's config), the word counts and widths of the .hex files, the
    packings (recomputed from the config and geometry), the latency and flush of the design, the
    npz arrays and the .bin images against the .hex words.
    """
    folder = os.fspath(folder)
    mpath = os.path.join(folder, "manifest.json")
    try:
        with open(mpath) as fh:
            m = json.load(fh)
    except OSError as exc:
        return [f"{mpath}: cannot read ({exc.strerror or exc})"]
    except json.JSONDecodeError as exc:
        return [f"{mpath}: not valid JSON ({exc})"]
    except UnicodeDecodeError:
        return [f"{mpath}: not a text file (not UTF-8)"]
    problems = _structure(m, mpath)
    if problems:
        return problems
    problems = _extra_files(folder, m["files"])
    try:
        files = m["files"]
        streams = m.get("streams") or [{"expected": "expected", "config": "config.toml"}]
        needed = ["dut.v", "tb.v", "stimulus.hex", "stimulus.coe", "stimulus.mif", "vectors.npz", "run_verilator.sh",
                  "run_iverilog.sh"]
        for st in streams:
            needed += [f"{st['expected']}.{ext}" for ext in ("hex", "coe", "mif")] + [st["config"]]
        for name in needed:
            if name not in files:
                problems.append(f"{mpath}: file {name} is not listed")
        for name, info in files.items():
            path = os.path.join(folder, name)
            if os.path.basename(name) != name or name == "manifest.json":
                problems.append(f"{mpath}: bad file entry {name!r}")
            elif not os.path.isfile(path):
                problems.append(f"{path}: missing")
            elif os.path.getsize(path) != info["bytes"]:
                problems.append(f"{path}: {os.path.getsize(path)} bytes, manifest says {info['bytes']}")
            elif _sha256(path) != info["sha256"]:
                problems.append(f"{path}: sha256 differs from the manifest")
        if problems:
            return problems
        problems += _consistency(folder, m, mpath)
    except (KeyError, TypeError, ValueError) as exc:
        problems.append(f"{mpath}: malformed manifest ({type(exc).__name__}: {exc})")
    return problems


#: What run_verilator.sh and run_iverilog.sh build inside the folder: not reported as extra files.
BUILD_PRODUCTS = ("obj_dir", "obj_dir.build.log", "dut_sim.v", "tb.vvp", "iverilog.log", "verilator.log",
                  "sim_build", "results.xml", "__pycache__")

_INT = (int,)
_NUM = (int, float)
# The manifest's layout, as write_vectors makes it: key -> type, or a nested layout.
_LAYOUT = {
    "emdfx_vectors": _INT, "pipeline": (str,), "module": (str,),
    "input": {"width": _INT, "height": _INT, "frames": _INT, "beats": _INT},
    "latency": _INT, "flush": _INT, "frame_delay": _INT, "streams": (list,),
    "testbench": {"seed": _INT, "stall": _NUM},
    "config": (dict,), "packing": {"stimulus": (dict,)}, "files": (dict,),
}
# The stream entries: one per output stream of the design.
_STREAM_LAYOUT = {"key": (str,), "pipeline": (str,), "expected": (str,), "config": (str,), "width": _INT,
                  "height": _INT, "frames": _INT, "beats": _INT, "packing": (dict,)}


def _structure(m, mpath, layout=_LAYOUT, where=""):
    """Problems with the manifest's layout (keys and their JSON types), before any value is used."""
    if not isinstance(m, dict):
        what = repr(where[:-1]) if where else "the top level"
        return [f"{mpath}: malformed manifest ({what} must be an object, got {type(m).__name__})"]
    problems = []
    for key, want in layout.items():
        name = f"{where}{key}"
        if key not in m:
            problems.append(f"{mpath}: malformed manifest (no {name!r})")
        elif isinstance(want, dict):
            problems += _structure(m[key], mpath, want, f"{name}.")
        elif not isinstance(m[key], want) or isinstance(m[key], bool):
            kinds = {"int": "an integer", "float": "a number", "str": "a string", "list": "an array", "dict": "an object"}
            want_text = " or ".join(kinds[t.__name__] for t in want)
            have = m[key]
            got = json.dumps(have) if isinstance(have, (bool, int, float, str)) or have is None else \
                kinds.get(type(have).__name__, type(have).__name__)
            problems.append(f"{mpath}: malformed manifest ({name!r} must be {want_text}, got {got[:40]})")
    if not where and not problems:
        for k, st in enumerate(m["streams"]):
            problems += _structure(st, mpath, _STREAM_LAYOUT, f"streams[{k}].")
        for name, info in m["files"].items():
            if not (isinstance(info, dict) and isinstance(info.get("sha256"), str)
                    and isinstance(info.get("bytes"), int) and not isinstance(info.get("bytes"), bool)):
                problems.append(f"{mpath}: malformed manifest (files[{name!r}] must be an object with "
                                f"\"sha256\" (a string) and \"bytes\" (an integer))")
    return problems


def _extra_files(folder, files):
    """Files and folders in ``folder`` that the manifest does not list (build products aside)."""
    known = set(files) | {"manifest.json"} | set(BUILD_PRODUCTS)
    return [f"{os.path.join(folder, name)}: not listed in the manifest (an extra file)"
            for name in sorted(os.listdir(folder)) if name not in known]


def rebuild(folder):
    """Problems found by re-exporting ``folder`` from its own ``config.toml`` and stimulus.

    Runs :func:`build_vectors` (the builder ``emdfx vectors`` uses) with the folder's config,
    its frames (``vectors.npz``), the testbench seed and stall, the source of its manifest and
    its frame stores (on chip or external), and compares every file byte for byte: ``dut.v``
    re-elaborated, the expected outputs recomputed by the integer model, the testbench, the
    scripts. ``vectors.npz`` is compared array by array (a zip archive may carry its write time)
    and ``manifest.json`` without its checksums (the files are compared themselves). Run
    :func:`verify` first: this assumes a consistent folder.
    """
    folder = os.fspath(folder)
    with open(os.path.join(folder, "manifest.json")) as fh:
        m = json.load(fh)
    p = pipelines.get_design(m["pipeline"], "pipeline")
    config = tuple(q.config_class.from_toml(os.path.join(folder, st["config"]))
                   for q, st in zip(_parts(p), m["streams"], strict=True))
    with np.load(os.path.join(folder, "vectors.npz")) as z:
        frames = z["frames"]
    tb = m["testbench"]
    again = build_vectors(m["pipeline"], frames, config, stall=tb["stall"], seed=tb["seed"], source=m["source"],
                          external_stores=bool(m.get("external_stores")))
    problems = []
    for name in sorted(set(again.files) | set(m["files"]) | {"manifest.json"}):
        mine, theirs = os.path.join(folder, name), again.files.get(name)
        if theirs is None:
            problems.append(f"{mine}: the rebuilt export has no such file")
        elif not os.path.isfile(mine):
            problems.append(f"{mine}: missing (the rebuilt export has it)")
        elif name.endswith(".npz"):
            with np.load(mine) as a, np.load(io.BytesIO(theirs)) as b:
                same = sorted(a.files) == sorted(b.files) and all(
                    a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]) for k in a.files)
            if not same:
                problems.append(f"{mine}: differs from the rebuilt export")
        elif name == "manifest.json":
            want = json.loads(theirs)   # as written: JSON types (lists, not tuples)
            for doc in (m, want):  # the files themselves are compared one by one
                doc.pop("files")
            if m != want:
                keys = sorted(k for k in set(m) | set(want) if m.get(k) != want.get(k))
                problems.append(f"{mine}: differs from the rebuilt export's manifest ({', '.join(keys)})")
        else:
            with open(mine, "rb") as fh:
                if fh.read() != theirs:
                    what = "the design re-elaborated from config.toml" if name == "dut.v" else "the rebuilt export"
                    problems.append(f"{mine}: differs from {what}")
    return problems


def _consistency(folder, m, mpath):
    problems = []
    pipeline = m["pipeline"]
    if pipeline not in pipelines.DESIGNS:
        return [f"{mpath}: unknown pipeline {pipeline!r}"]
    p = pipelines.DESIGNS[pipeline]
    parts = _parts(p)
    if len(m["streams"]) != len(parts):
        return [f"{mpath}: {len(m['streams'])} streams, the {pipeline} design has {len(parts)}"]
    configs = []
    for q, st in zip(parts, m["streams"]):
        cpath = os.path.join(folder, st["config"])
        with open(cpath) as fh:
            toml_text = fh.read()
        recorded = m["config"] if len(parts) == 1 else m["config"].get(st["key"])
        if tomllib.loads(toml_text) != recorded:
            problems.append(f"{cpath}: differs from the manifest's config")
        try:
            configs.append(q.config_class.from_toml_string(toml_text))
        except (InputError, ParameterError) as exc:
            return problems + [f"{cpath}: {exc}"]
    inp = m["input"]
    external = m.get("external_stores") or {}    # absent from folders exported before it
    _, top, _, desc = _describe(pipeline, configs, inp["width"], inp["height"], inp["frames"], bool(external))
    checks = [("input.beats", inp["beats"], inp["frames"] * inp["width"] * inp["height"])]
    for key, want in desc.items():
        have = m.get(key) if key != "external_stores" else external
        if key == "streams":
            have = [{k: v for k, v in st.items() if k != "expected_overflow"} for st in m["streams"]]
        checks.append((key, have, want))
    packs = {"stimulus": export.packing_of(8, top.tdata_in, name="pixel")}
    if len(parts) == 1:
        packs["expected"] = export.Packing(*_packing_args(desc["streams"][0]["packing"]))
    for kind, pack in packs.items():
        checks.append((f"packing.{kind}", m["packing"].get(kind), pack.to_dict()))
    for key, have, want in checks:
        if have != want:
            problems.append(f"{mpath}: {key} is {have!r}, the design and config give {want!r}")
    with np.load(os.path.join(folder, "vectors.npz")) as z:
        npz = {k: z[k] for k in z.files}
    kinds = [("stimulus", inp["beats"], packs["stimulus"])]
    kinds += [(st["expected"], st["beats"], export.Packing(*_packing_args(rec["packing"])))
              for st, rec in zip(m["streams"], desc["streams"])]
    for kind, beats, pack in kinds:
        hpath = os.path.join(folder, f"{kind}.hex")
        words = export.read_hex(hpath)
        if len(words) != beats:
            problems.append(f"{hpath}: {len(words)} words, manifest says {beats}")
            continue
        bits = pack.word_bits
        if any(w >> bits for w in words):
            problems.append(f"{hpath}: words wider than {bits} bits")
        if f"{kind}_words" not in npz or export.words_to_ints(npz[f"{kind}_words"]) != words:
            problems.append(f"{os.path.join(folder, 'vectors.npz')}: {kind}_words differ from {kind}.hex")
        elif f"{kind}.bin" in m["files"]:   # absent from folders exported before the .bin images
            bpath = os.path.join(folder, f"{kind}.bin")
            with open(bpath, "rb") as fh:
                if fh.read() != export.bin_bytes(pack, npz[f"{kind}_words"]):
                    problems.append(f"{bpath}: differs from {kind}.hex")
    return problems


def _packing_args(d):
    """``(fields, tdata_bits)`` of a :class:`export.Packing` from its manifest form."""
    return tuple(export.Field(**f) for f in d["fields"]), d["tdata_bits"]
