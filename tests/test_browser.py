"""The student notebooks in a real browser: JupyterLab driven by headless Chromium.

A freshly built student bundle (``labkit bundle``) is served by one JupyterLab
server (127.0.0.1, a free port, a token, ``--no-browser``, its own Jupyter
config and runtime folders), whose kernels import the *bundle's* labkit, the
student edition with every graded function a stub: the bundle's notebooks
run as a student runs them (asserted from the kernel). Playwright drives
Debian's ``/usr/bin/chromium`` through each notebook in order, as a student
does:

1. *Run All* on the untouched notebook: the only error is the first check's
   ``NotImplementedError``, shown as one line (no traceback of labkit).
2. Type the solution of every graded function into its cell (the body of
   ``solutions/``), save, and *Run All* again: no error at all, every
   visible check passes, every explorer renders as widgets (sliders, not a
   text repr), and dragging one of its sliders redraws its figure.

Notebook 3 therefore saves the student's own map, which notebook 5 then
localizes in, with the functions it loads from the saved notebooks 1, 2
and 4. This is the one run of every finished notebook on the bundle, in order;
``tests/test_bundle.py`` runs them headless only where Chromium is absent.
Screenshots go to ``out/browser-screenshots/`` (printed), for a person
to look at. The test is skipped only where ``/usr/bin/chromium`` is absent.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = REPO / "notebooks"
SOLUTIONS = REPO / "solutions"
NAMES = ["01_motion", "02_beam_model", "03_mapping", "04_resampling", "05_mcl"]
CHROMIUM = Path("/usr/bin/chromium")
SHOTS = REPO / "out" / "browser-screenshots"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]  # fmt: skip
RUN_TIMEOUT = 150.0  # seconds for one Run All (the notebooks take < 90 s in nbclient)

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not CHROMIUM.exists(), reason=f"{CHROMIUM} is absent (apt-get install chromium)"
    ),
]

#: JupyterLab user settings of the test's server: no news pop-up, every cell in the DOM,
#: widget state saved with the notebook (so a reopened notebook shows its explorers).
USER_SETTINGS = {
    "@jupyterlab/apputils-extension/notification.jupyterlab-settings": {
        "fetchNews": "false", "checkForUpdates": False},
    "@jupyterlab/notebook-extension/tracker.jupyterlab-settings": {"windowingMode": "none"},
    "@jupyter-widgets/jupyterlab-manager/plugin.jupyterlab-settings": {"saveState": True},
}  # fmt: skip

# -- what the page is asked (the notebook model, through JupyterLab's exposed app) ----------
CELLS_JS = """() => {
  const panel = window.jupyterapp.shell.currentWidget;
  return panel.content.widgets.map((cell) => {
    const m = cell.model;
    const outs = [];
    if (m.type === 'code') {
      for (let j = 0; j < m.outputs.length; j++) {
        const o = m.outputs.get(j).toJSON();
        const data = o.data || {};
        outs.push({type: o.output_type, name: o.name || '', ename: o.ename || '',
                   evalue: o.evalue || '', traceback: o.traceback || [],
                   text: [].concat(o.text || data['text/plain'] || []).join(''),
                   mimes: Object.keys(data)});
      }
    }
    const nbg = (m.getMetadata && m.getMetadata('nbgrader')) || {};
    return {type: m.type, grade_id: nbg.grade_id || '', outputs: outs,
            count: m.type === 'code' ? m.executionCount : null};
  });
}"""
BUSY_JS = """() => {
  const panel = window.jupyterapp.shell.currentWidget;
  const kernel = panel.sessionContext.session && panel.sessionContext.session.kernel;
  const queued = [...panel.node.querySelectorAll('.jp-InputArea-prompt')]
      .some((p) => p.textContent.includes('*'));
  return {queued, status: kernel ? kernel.status : 'none'};
}"""
PROMPTS_JS = """() => [...window.jupyterapp.shell.currentWidget.node
    .querySelectorAll('.jp-InputArea-prompt')].map((p) => p.textContent)"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Lab:
    """A running JupyterLab: its URL, token and the folder it serves."""

    url: str
    token: str
    root: Path
    log: Path


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lab]:
    """Start JupyterLab on a fresh student bundle's notebooks, its labkit first on the kernels'
    path; stop it at the end."""
    from labkit.bundle import build_bundle

    base = tmp_path_factory.mktemp("browser")
    bundle = build_bundle(base / "dist", make_zip=False)
    root = bundle / "notebooks"
    config, runtime = base / "jupyter-config", base / "jupyter-runtime"
    for name, value in USER_SETTINGS.items():
        target = config / "lab" / "user-settings" / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps(value), encoding="utf-8")
    runtime.mkdir()
    port, token = _free_port(), secrets.token_hex(16)
    env = {**os.environ, "JUPYTER_CONFIG_DIR": str(config), "JUPYTER_RUNTIME_DIR": str(runtime),
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "MPLBACKEND": "Agg", "PYTHONPATH": str(bundle)}  # fmt: skip
    env.pop("LABKIT_STUDENT_DIR", None)
    log = base / "jupyterlab.log"
    cmd = [sys.executable, "-m", "jupyter", "lab", "--no-browser", "--ip=127.0.0.1",
           f"--port={port}", "--port-retries=0", f"--IdentityProvider.token={token}",
           f"--ServerApp.root_dir={root}", "--LabApp.expose_app_in_browser=True",
           "--ServerApp.open_browser=False"]  # fmt: skip
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.append("--allow-root")  # CI containers run as root
    with log.open("w") as out:
        server = subprocess.Popen(cmd, cwd=root, env=env, stdout=out, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=2):
                    break
            except OSError:
                if server.poll() is not None or time.monotonic() > deadline:
                    pytest.fail(f"JupyterLab did not start:\n{log.read_text()[-3000:]}")
                time.sleep(0.3)
        yield Lab(url, token, root, log)
    finally:
        server.terminate()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()


@pytest.fixture(scope="module")
def page(lab: Lab) -> Iterator[Any]:
    """One Chromium page (1280 x 900) for the whole module."""
    playwright_api = pytest.importorskip("playwright.sync_api")
    with playwright_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        context = browser.new_context(viewport={"width": 1280, "height": 900})
        pg = context.new_page()
        pg.set_default_timeout(30_000)
        yield pg
        context.close()
        browser.close()


def _solution_sources(name: str) -> dict[str, str]:
    """The solution cells of ``solutions/name``, as a student would write them (no markers)."""
    nb = json.loads((SOLUTIONS / name / f"{name}.ipynb").read_text(encoding="utf-8"))
    out = {}
    for cell in nb["cells"]:
        meta = cell.get("metadata", {}).get("nbgrader", {})
        if cell["cell_type"] == "code" and meta.get("solution"):
            lines = "".join(cell["source"]).splitlines()
            markers = ("### BEGIN SOLUTION", "### END SOLUTION")
            kept = [ln for ln in lines if ln.strip() not in markers]
            out[meta["grade_id"]] = "\n".join(kept)
    return out


def _open(page: Any, lab: Lab, name: str) -> None:
    # reset: a fresh workspace, so the notebooks closed before are not reopened (with kernels)
    page.goto(f"{lab.url}/lab/tree/{name}/{name}.ipynb?token={lab.token}&reset")
    page.wait_for_function(
        "() => window.jupyterapp && window.jupyterapp.shell.currentWidget"
        " && window.jupyterapp.shell.currentWidget.sessionContext"
        " && window.jupyterapp.shell.currentWidget.sessionContext.session"
        " && window.jupyterapp.shell.currentWidget.sessionContext.session.kernel"
        " && window.jupyterapp.shell.currentWidget.sessionContext.session.kernel.status"
        " === 'idle'",
        timeout=60_000,
    )


def _close(page: Any) -> None:
    """Save the current notebook, shut its kernel down and close it (one notebook at a time)."""
    page.evaluate(
        "async () => { const panel = window.jupyterapp.shell.currentWidget;"
        " await panel.context.save(); await panel.sessionContext.shutdown(); panel.dispose(); }"
    )


def _run_all(page: Any) -> float:
    """Run every cell and wait until nothing is queued; return the seconds it took."""
    before = page.evaluate(PROMPTS_JS)
    start = time.monotonic()
    page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")
    deadline = start + 5  # until the run shows: a prompt queued ([*]) or numbered anew
    while (time.monotonic() < deadline and not page.evaluate(BUSY_JS)["queued"]
           and page.evaluate(PROMPTS_JS) == before):  # fmt: skip
        time.sleep(0.1)
    while True:
        busy = page.evaluate(BUSY_JS)
        if not busy["queued"] and busy["status"] == "idle":
            break
        if time.monotonic() - start > RUN_TIMEOUT:
            pytest.fail(f"Run All did not finish within {RUN_TIMEOUT:.0f} s")
        time.sleep(0.25)
    time.sleep(0.5)  # let the last outputs (widgets) render
    return time.monotonic() - start


def _cells(page: Any) -> list[dict[str, Any]]:
    return list(page.evaluate(CELLS_JS))


def _errors(cells: list[dict[str, Any]]) -> list[tuple[int, dict[str, Any]]]:
    return [(i, o) for i, c in enumerate(cells) for o in c["outputs"] if o["type"] == "error"]


def _cell(page: Any, index: int) -> Any:
    """Cell ``index`` of the notebook in the current tab."""
    panel = page.evaluate("() => window.jupyterapp.shell.currentWidget.id")
    return page.locator(f"[id='{panel}'] .jp-Notebook .jp-Cell").nth(index)


def _kernel_says(page: Any, code: str) -> str:
    """Run ``code`` in the current notebook's kernel (not in a cell); return what it printed."""
    return str(page.evaluate(
        """async (code) => {
          const kernel = window.jupyterapp.shell.currentWidget.sessionContext.session.kernel;
          let out = '';
          const future = kernel.requestExecute({code, silent: false, store_history: false});
          future.onIOPub = (msg) => {
            if (msg.header.msg_type === 'stream') { out += msg.content.text; } };
          await future.done;
          return out; }""", code))  # fmt: skip


def _type_into(page: Any, index: int, source: str) -> None:
    """Replace the text of cell ``index`` by ``source``, through its editor, as typed text."""
    editor = _cell(page, index).locator(".cm-content")
    editor.scroll_into_view_if_needed()
    editor.click()
    page.keyboard.press("Control+a")
    page.keyboard.press("Delete")
    page.keyboard.insert_text(source)  # one input event: no auto-indent, no auto-closed brackets


def _explorer_cells(name: str) -> list[int]:
    nb = json.loads((NOTEBOOKS / name / f"{name}.ipynb").read_text(encoding="utf-8"))
    pattern = re.compile(r"^widgets\.\w+_explorer\(", re.MULTILINE)
    return [i for i, c in enumerate(nb["cells"])
            if c["cell_type"] == "code" and pattern.search("".join(c["source"]))]  # fmt: skip


def _figure_src(cell: Any) -> str:
    images = cell.locator(".widget-output img")
    return str(images.first.get_attribute("src")) if images.count() else ""


def _drag_first_slider(page: Any, cell: Any) -> None:
    handle = cell.locator(".widget-slider .noUi-handle").first
    handle.scroll_into_view_if_needed()
    box = handle.bounding_box()
    assert box is not None, "the slider's handle is not visible"
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 40, y, steps=8)
    page.mouse.up()


def test_notebooks_in_a_browser(lab: Lab, page: Any) -> None:
    """In JupyterLab, does each notebook stop at its stub, then run clean with the solutions?"""
    if SHOTS.exists():
        shutil.rmtree(SHOTS)
    SHOTS.mkdir(parents=True)
    print(f"\nscreenshots: {SHOTS}")
    timings: dict[str, float] = {}
    try:
        _walk_through(lab, page, timings)
    except BaseException:
        page.screenshot(path=str(SHOTS / "failure.png"))
        raise
    print("Run All with the functions written: "
          + ", ".join(f"{n} {s:.0f} s" for n, s in timings.items()))  # fmt: skip


def _walk_through(lab: Lab, page: Any, timings: dict[str, float]) -> None:
    for name in NAMES:
        _open(page, lab, name)
        # 1. the untouched notebook: the first check says what to do, in one line
        seconds = _run_all(page)
        edition = _kernel_says(page, "import labkit; print(labkit.is_student_edition(), "
                                     "labkit.__file__)").split()  # fmt: skip
        assert edition[0] == "True", f"{name}: the kernel's labkit is {edition}, not the bundle's"
        assert Path(edition[1]).is_relative_to(lab.root.parent), edition
        cells = _cells(page)
        errors = _errors(cells)
        assert len(errors) == 1, f"{name}: expected one error (the first stub), got {errors}"
        index, err = errors[0]
        assert cells[index]["grade_id"].startswith("check_"), (name, cells[index])
        assert err["ename"] == "NotImplementedError", err
        assert "is not implemented yet" in err["evalue"], err
        assert len(err["traceback"]) == 1, err  # the message alone, no traceback
        assert "labkit" not in err["traceback"][0], err
        _cell(page, index).scroll_into_view_if_needed()
        _cell(page, index).screenshot(path=str(SHOTS / f"{name}-1-first-stub.png"))
        assert _cell(page, index).locator("text=is not written yet").count() >= 1
        # 2. the student writes every function (typed into its cell), saves, runs all again
        solutions = _solution_sources(name)
        for i, cell in enumerate(cells):
            if cell["grade_id"] in solutions:
                _type_into(page, i, solutions[cell["grade_id"]])
        page.evaluate("() => window.jupyterapp.commands.execute('docmanager:save')")
        seconds = _run_all(page)
        timings[name] = seconds
        cells = _cells(page)
        assert not _errors(cells), f"{name}: errors after writing the functions: {_errors(cells)}"
        for cell in cells:
            if cell["grade_id"].startswith("check_"):
                fn = cell["grade_id"].removeprefix("check_")
                text = "".join(o["text"] for o in cell["outputs"])
                assert f"visible checks of {fn} passed" in text, (name, fn, text)
        if name == "05_mcl":  # in the map the student's notebook 3 saved, with their functions
            log = "".join(o["text"] for c in cells for o in c["outputs"])
            assert "map: ../03_mapping/out/arena_built.yaml" in log, log
            for origin in ("01_motion/01_motion.ipynb", "02_beam_model/02_beam_model.ipynb",
                           "04_resampling/04_resampling.ipynb"):  # fmt: skip
                assert f"from {origin} (written)" in log, log
            found = re.search(r"final error ([0-9.]+) m, ([0-9.]+) deg; within 0.2 m for good",
                              log)  # fmt: skip
            assert found, log
            assert float(found[1]) < 0.2
            assert float(found[2]) < 10.0
        first_check = next(i for i, c in enumerate(cells) if c["grade_id"].startswith("check_"))
        _cell(page, first_check - 1).scroll_into_view_if_needed()
        _cell(page, first_check - 1).screenshot(path=str(SHOTS / f"{name}-2-typed-function.png"))
        _cell(page, first_check).screenshot(path=str(SHOTS / f"{name}-2-check-passes.png"))
        # 3. the explorers are widgets, and a slider redraws the figure
        explorers = _explorer_cells(name)
        assert explorers, f"{name} has no explorer"
        for k, i in enumerate(explorers):
            cell = _cell(page, i)
            cell.scroll_into_view_if_needed()
            assert cell.locator(".widget-slider").count() >= 1, f"{name}: cell {i} has no slider"
            plain = " ".join(o["text"] for o in cells[i]["outputs"])
            assert "application/vnd.jupyter.widget-view+json" in str(cells[i]["outputs"]), plain
            assert cell.locator("text=Error displaying widget").count() == 0
            page.wait_for_function(
                "(i) => window.jupyterapp.shell.currentWidget.content.widgets[i].node"
                ".querySelector('.widget-output img')", arg=i, timeout=60_000)  # fmt: skip
            before = _figure_src(cell)
            cell.screenshot(path=str(SHOTS / f"{name}-3-explorer{k + 1}-before.png"))
            _drag_first_slider(page, cell)
            page.wait_for_function(
                "([i, before]) => { const img = window.jupyterapp.shell.currentWidget.content"
                ".widgets[i].node.querySelector('.widget-output img');"
                " return img && img.src !== before; }",
                arg=[i, before], timeout=90_000)  # fmt: skip
            time.sleep(0.3)
            cell.screenshot(path=str(SHOTS / f"{name}-4-explorer{k + 1}-after.png"))
            assert _figure_src(cell) != before
        page.screenshot(path=str(SHOTS / f"{name}-5-page.png"))
        _close(page)
        # 4. reopened with no kernel running: the explorers show their saved last state
        _open(page, lab, name)
        for k, i in enumerate(explorers):
            cell = _cell(page, i)
            cell.scroll_into_view_if_needed()
            page.wait_for_function(
                "(i) => window.jupyterapp.shell.currentWidget.content.widgets[i].node"
                ".querySelector('.widget-output img, .jp-OutputArea-output')", arg=i)  # fmt: skip
            time.sleep(0.5)
            cell.screenshot(path=str(SHOTS / f"{name}-6-reopened-explorer{k + 1}.png"))
            assert cell.locator("text=model not found").count() == 0, f"{name}: cell {i}"
            assert cell.locator(".widget-slider").count() >= 1, f"{name}: cell {i} reopened"
            assert cell.locator("text=run this cell again").count() == 1
        _close(page)
    assert (lab.root / "03_mapping" / "out" / "arena_built.yaml").is_file()
