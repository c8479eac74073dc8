"""The study's figures (efb_pin.study.figures) and its HTML report (efb_pin.study.html)."""

from __future__ import annotations

import base64
import json
import re
import struct
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from efb_pin.operator.characters import character_strokes, resample_polyline
from efb_pin.study.figures import FIGURE_NAMES, select_drawings, write_figures
from efb_pin.study.html import PNG_SIGNATURE, markdown_table_to_html, write_report_html

CHARS = ("A", "4")
NETS = ("mlp", "lstm")
SEEDS = (0, 1)
RECORDINGS = (100, 101)
TRIALS = 3
RUN_WO = {"feedback": False, "reading": "previous", "gain": 1.0, "timing": "train"}
RUN_W = {"feedback": True, "reading": "previous", "gain": 1.0, "timing": "train"}
RUN_OTHER = {"feedback": True, "reading": "two_pass", "gain": 0.5, "timing": "train"}
# the one trace file the fixture leaves out: LSTM, '4', with feedback, seed 0, recording 100
MISSING = ("lstm", "4", True)


def _trace(char: str, offset: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """A pen-tip trace writing ``char`` (5 cm high) with pen-up moves between strokes."""
    xy, ink = [], []
    for s in character_strokes(char, 0.05, origin=(0.3, 0.1)):
        p = resample_polyline(s, 0.0008)
        if xy:  # pen up: travel to the stroke's start
            a = xy[-1][-1]
            xy.append(np.linspace(a, p[0], 12))
            ink.append(np.zeros(12, bool))
        xy.append(p)
        ink.append(np.ones(len(p), bool))
    xy = np.concatenate(xy)
    xy = xy + offset + 0.3 * offset * rng.standard_normal(xy.shape).cumsum(axis=0) / 30
    return xy.astype(np.float32), np.concatenate(ink)


def _theta(T: int, scale: float, rng) -> np.ndarray:
    t = np.arange(T)[:, None] * 0.002
    w = np.linspace(1.0, 3.0, 6)[None, :]
    return (0.4 * scale * np.sin(w * t + 0.3) + 0.002 * rng.standard_normal((T, 6))).astype(
        np.float32)


def _training(net: str, content: str, seed: int) -> dict:
    return {"network": net, "content": content, "timing": "paper", "seed": seed,
            "data": {"char": "A", "n_demos": 7, "seed": 0}, "epochs": 20, "threads": 1, "key": f"lower_{net}_{content.replace(',', '')}{seed}",
            "best_epoch": 18, "val_loss": 0.02}


def _doc(training: dict, char: str, rec: int, run: dict, key: str, rng) -> dict:
    good = 0.6 if run["feedback"] else 0.4
    trials = [{"seed": 1000 + i,
               "iou_2mm": float(np.clip(good + 0.1 * rng.standard_normal(), 0, 1)),
               "iou_4mm": 0.7, "distance_mm": None if i == 2 else 1.2,
               "angular_mse": float(1e-4 * (0.5 if run["feedback"] else 1.0) * (1 + rng.random())),
               "diverged": None} for i in range(TRIALS)]
    return {"format": "efb_pin.study.eval", "key": key, "training": training,
            "character": char, "recording": rec, "run": run, "settings": {},
            "timing": {"horizon": 10, "refresh": 10},
            "trial_seeds": [1000 + i for i in range(TRIALS)], "trials": trials,
            "summary": {"iou_2mm": {"mean": None, "std": None}}, "seconds": 1.0}


def _write_npz(store: Path, key: str, char: str, feedback: bool, rng) -> None:
    ref_xy, ref_ink = _trace(char, 0.0, rng)
    out_xy, out_ink = _trace(char, 0.0008 if feedback else 0.002, rng)
    T_up, T = len(ref_xy), len(out_xy)
    (store / "eval").mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        store / "eval" / f"{key}.npz", pen_xy=out_xy, ink=out_ink, theta=_theta(T, 1.02, rng),
        upper_pen_xy=ref_xy, upper_ink=ref_ink, upper_theta=_theta(T_up, 1.0, rng),
        correction=rng.standard_normal((T // 10, 18)).astype(np.float32))


def _write_history(store: Path, training: dict, rng) -> None:
    d = store / training["key"]
    d.mkdir(parents=True, exist_ok=True)
    ep = list(range(1, 21))
    tr = list(0.5 * np.exp(-0.15 * np.arange(20)) + 0.01 + 0.002 * rng.random(20))
    va = list(0.6 * np.exp(-0.12 * np.arange(20)) + 0.02)
    (d / "history.json").write_text(json.dumps({"epoch": ep, "train_loss": tr, "val_loss": va}))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Fake parts 'main' (2 networks x 2 characters x 2 seeds x 2 recordings x 3 runs) and
    'preliminary' (content theta), with traces and histories in a store."""
    rng = np.random.default_rng(0)
    store = tmp_path_factory.mktemp("store")
    parts: dict[str, list[dict]] = {"main": [], "preliminary": []}
    n = 0
    for net in NETS:
        for seed in SEEDS:
            tr = _training(net, "theta,dtheta,tau", seed)
            _write_history(store, tr, rng)
            for char in CHARS:
                for rec in RECORDINGS:
                    for run in (RUN_WO, RUN_W, RUN_OTHER):
                        key = f"{n:016x}"
                        n += 1
                        parts["main"].append(_doc(tr, char, rec, run, key, rng))
                        first = seed == 0 and rec == 100 and run is not RUN_OTHER
                        if first and (net, char, run["feedback"]) != MISSING:
                            _write_npz(store, key, char, run["feedback"], rng)
    for net in NETS:  # preliminary: content theta; the LSTM's history is missing
        tr = _training(net, "theta", 0)
        if net == "mlp":
            _write_history(store, tr, rng)
        for run in (RUN_WO, RUN_W):
            key = f"{n:016x}"
            n += 1
            parts["preliminary"].append(_doc(tr, "A", 100, run, key, rng))
    out = store.parent / (store.name + "_figures")
    paths = write_figures(out, parts, store)
    return {"store": store, "parts": parts, "out": out, "paths": paths}


def _png_size(path: Path) -> tuple[int, int]:
    b = path.read_bytes()
    assert b[:8] == PNG_SIGNATURE, f"{path.name} is not a PNG"
    assert b[12:16] == b"IHDR"
    return struct.unpack(">II", b[16:24])


def _check_files(out: Path, paths) -> None:
    assert [p.name for p in paths] == [f"{n}.{e}" for n in FIGURE_NAMES for e in ("png", "svg")]
    for p in paths:
        assert p.parent == out and p.is_file()
        if p.suffix == ".png":
            w, h = _png_size(p)
            assert w > 0 and h > 0
        else:
            root = ET.parse(p).getroot()
            assert root.tag.endswith("svg")
            assert float(root.get("width").rstrip("pt")) > 0
    assert not [f for f in out.iterdir() if f.name.endswith(".tmp")], "temporary files left"


def test_figures_written(study):
    _check_files(study["out"], study["paths"])
    info = study["paths"].info
    assert not [n for n in FIGURE_NAMES if "error" in info[n]], info


def test_drawings_grid(study):
    d = study["paths"].info["drawings"]
    assert d["part"] == "main"
    assert d["setup"] == ["theta,dtheta,tau", "paper", "A"]
    assert d["rows"] == list(CHARS)
    assert d["columns"] == ["MLP w/o feedback", "MLP w/ feedback",
                            "LSTM w/o feedback", "LSTM w/ feedback"]
    assert d["panels"] == len(NETS) * len(CHARS) * 2 - 1 == len(d["drawn"])
    assert d["missing"] == [{"panel": "LSTM w/ feedback '4'", "why": "traces missing"}]
    # the grid image is about 4 panels wide and 2 high
    w, h = _png_size(study["out"] / "drawings.png")
    assert 1.3 < w / h < 3.0


def test_select_drawings_smallest_seed_and_recording(study):
    sel = select_drawings(study["parts"])
    assert set(sel) == {(n, c, fb) for n in NETS for c in CHARS for fb in (False, True)}
    for (net, char, fb), doc in sel.items():
        assert doc["training"]["seed"] == 0 and doc["recording"] == 100
        assert doc["training"]["network"] == net and doc["character"] == char
        assert doc["run"]["feedback"] is fb and doc["run"]["reading"] == "previous"


def test_bars_pool_every_trial(study):
    for name, metric in (("bars_iou", "iou_2mm"), ("bars_angular", "angular_mse")):
        bars = study["paths"].info[name]["bars"]
        assert len(bars) == len(NETS) * len(CHARS) * 2
        docs = [d for d in study["parts"]["main"]
                if d["training"]["network"] == "mlp" and d["character"] == "4"
                and d["run"] == RUN_W]
        vals = [t[metric] for d in docs for t in d["trials"]]
        b = bars["MLP w/ feedback '4'"]
        assert b["n"] == len(SEEDS) * len(RECORDINGS) * TRIALS == len(vals)
        assert b["mean"] == pytest.approx(np.mean(vals))
        assert b["std"] == pytest.approx(np.std(vals))


def test_joint_traces_and_losses(study):
    info = study["paths"].info
    assert info["joint_traces"]["network"] == "mlp" and info["joint_traces"]["character"] == "4"
    assert info["joint_traces"]["columns"] == ["w/o feedback", "w/ feedback"]
    loss = info["loss_curves"]
    assert len(loss["lines"]) == len(NETS) * len(SEEDS) + 1  # + preliminary MLP
    assert loss["lines"][0] == "MLP / theta / paper / seed 0"
    assert [m["why"] for m in loss["missing"]] == ["history.json missing"]


def test_figures_robust_to_missing_pieces(tmp_path, study):
    # one network, one character, a part not named main, no trace or history at all
    docs = [d for d in study["parts"]["main"]
            if d["training"]["network"] == "mlp" and d["character"] == "A"]
    empty_store = tmp_path / "store"
    empty_store.mkdir()
    paths = write_figures(tmp_path / "a", {"other": docs}, empty_store)
    _check_files(tmp_path / "a", paths)
    d = paths.info["drawings"]
    assert d["part"] == "other" and d["rows"] == ["A"] and len(d["columns"]) == 2
    assert d["panels"] == 0 and len(d["missing"]) == 2
    assert len(paths.info["bars_iou"]["bars"]) == 2
    assert paths.info["loss_curves"]["lines"] == []
    # nothing at all, and malformed documents
    bad = [{"format": "efb_pin.study.eval"}, {"training": None, "run": None, "trials": [None]}]
    for i, parts in enumerate(({}, {"main": []}, {"main": bad})):
        paths = write_figures(tmp_path / f"e{i}", parts, empty_store)
        _check_files(tmp_path / f"e{i}", paths)
        assert paths.info["drawings"]["panels"] == 0
        assert not [n for n in FIGURE_NAMES if "error" in paths.info[n]], paths.info


def test_markdown_table_converter():
    md = ("| metric | w/o | w/ |\n"
          "|:---|---:|:---:|\n"
          "| IoU <2 mm> | 0.41 ± 0.03 | **0.55** |\n"
          "| a \\| b | `x<y` |\n"
          "| angular [rad²] | 1.2e-4 | 6.1e-5 |\n"
          "\n"
          "note: n = 15 & more")
    out = markdown_table_to_html(md)
    assert out.count("<table>") == 1
    assert out.count("<tr>") == 4  # header + 3 rows
    assert len(re.findall(r"<th[ >]", out)) == 3
    assert len(re.findall(r"<td[ >]", out)) == 9  # the short row is padded
    assert "IoU &lt;2 mm&gt;" in out and "<2 mm>" not in out
    assert "<code>x&lt;y</code>" in out and "<strong>0.55</strong>" in out
    assert "a | b" in out
    assert 'style="text-align:right"' in out and 'style="text-align:center"' in out
    assert "<p>note: n = 15 &amp; more</p>" in out


class _Collector(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))

    def handle_data(self, data):
        self.text.append(data)


def test_report_html(tmp_path, study):
    tables = [("Main: IoU and angular error", "| a | b |\n|---|---|\n| 1 | <x> |"),
              ("Preliminary <contents>", "| c |\n|---|\n| 2 |")]
    spec = {"name": "fake", "epochs": 20, "characters": ["A", "4"],
            "parts": [{"name": "main", "networks": ["mlp", "lstm"], "seeds": [0, 1]}]}
    path = write_report_html(
        tmp_path / "report.html", "Fake study <test>", spec, tables, list(study["paths"]),
        {"collect": 1.5, "train": 12.25, "total": 20.0}, {"python": "3.11", "torch": "2.x"},
        "0123abcd")
    text = path.read_text(encoding="utf-8")
    p = _Collector()
    p.feed(text)
    p.close()
    body = "".join(p.text)
    for title, _ in tables:
        assert title in body
    assert "Fake study <test>" in body and "<test>" not in text.replace("&lt;test&gt;", "")
    imgs = [a for t, a in p.tags if t == "img"]
    assert len(imgs) == len(FIGURE_NAMES)
    prefix = "data:image/png;base64,"
    for a in imgs:
        assert a["src"].startswith(prefix)
        assert base64.b64decode(a["src"][len(prefix):])[:8] == PNG_SIGNATURE
    assert "http://" not in text and "https://" not in text
    assert not [t for t, a in p.tags if t in ("link", "script")]
    assert not [a for _, a in p.tags if "src" in a and not a["src"].startswith("data:")]
    assert sum(t == "table" for t, _ in p.tags) >= 5  # spec, 2 tables, timings, versions
    assert "0123abcd" in body and "12.25" in body and "torch" in body
    assert not [f for f in tmp_path.iterdir() if f.name.endswith(".tmp")]
    # no commit, a missing figure: still a page, with a note
    path2 = write_report_html(tmp_path / "r2.html", "t", {}, [], [tmp_path / "nope.png"],
                              {}, {}, None)
    t2 = path2.read_text(encoding="utf-8")
    assert "no PNG to show" in t2 and "Commit unknown" in t2 and "<img" not in t2
