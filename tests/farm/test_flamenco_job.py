"""The Flamenco job type farm/fpc_render_dataset.js: it parses, and compileJob authors N
shard tasks and a merge task depending on all of them, whose commands the fpc command line
accepts. Run with Node.js standing in for Flamenco's JavaScript runtime (skipped without
node)."""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from fpc.tests.conftest import REPO

JOB_FILE = REPO / "farm" / "fpc_render_dataset.js"
NODE = shutil.which("node")
pytestmark = pytest.mark.skipif(NODE is None, reason="node (Node.js) is not installed")

# Flamenco's author/path/print, recording what compileJob authors, then the job as JSON.
HARNESS = r"""
const fs = require("fs"), vm = require("vm"), nodePath = require("path");
const [file, settingsJson] = process.argv.slice(2);
const tasks = [];
const author = {
  Task(name, type) {
    const task = { name, type, commands: [], deps: [] };
    task.addCommand = (c) => task.commands.push(c);
    task.addDependency = (t) => task.deps.push(t.name);
    return task;
  },
  Command(name, parameters) { return { name, parameters }; },
};
const path = { join: nodePath.posix.join, dirname: nodePath.posix.dirname, basename: nodePath.posix.basename };
const context = { author, path, print: () => {}, Number, String };
vm.createContext(context);
vm.runInContext(fs.readFileSync(file, "utf8") + "\nthis.JOB_TYPE = JOB_TYPE; this.compileJob = compileJob;", context);
const job = { settings: {}, addTask: (t) => tasks.push(t) };
for (const s of context.JOB_TYPE.settings) if ("default" in s) job.settings[s.key] = s.default;
Object.assign(job.settings, JSON.parse(settingsJson));
try {
  context.compileJob(job);
  console.log(JSON.stringify({ label: context.JOB_TYPE.label, keys: context.JOB_TYPE.settings.map((s) => s.key), tasks }));
} catch (e) {
  console.log(JSON.stringify({ error: String(e) }));
}
"""


def _compile(tmp_path, **settings) -> dict:
    harness = tmp_path / "harness.js"
    harness.write_text(HARNESS)
    base = {"dataset_dir": "/farm/ds", "blendfile": "/farm/heads.blend", "samples": 10}
    run = subprocess.run(
        [NODE, str(harness), str(JOB_FILE), json.dumps({**base, **settings})],
        capture_output=True, text=True, timeout=60, check=True,
    )  # fmt: skip
    return json.loads(run.stdout)


def test_job_file_is_valid_javascript():
    subprocess.run([NODE, "--check", str(JOB_FILE)], check=True, timeout=60)


def test_compile_job_authors_shards_and_a_merge_the_cli_accepts(tmp_path):
    from fpc.fpc_addon.cli.main import build_parser

    job = _compile(tmp_path, shards=3, identities="A,B", seed=4, engine="cycles")
    assert job["label"] == "FPC Render Dataset" and "blendfile" in job["keys"]
    tasks = job["tasks"]
    assert [t["name"] for t in tasks] == [
        "render-shard-1-of-3", "render-shard-2-of-3", "render-shard-3-of-3", "merge-dataset"
    ]  # fmt: skip
    merge = tasks[-1]
    assert merge["deps"] == [t["name"] for t in tasks[:3]]
    parser = build_parser()
    shard_dirs = []
    for i, task in enumerate(tasks[:3], start=1):
        (command,) = task["commands"]
        assert command["name"] == "blender-render" and task["type"] == "blender"
        p = command["parameters"]
        assert p["exe"] == "{blender}" and p["blendfile"] == "/farm/heads.blend"
        assert p["args"][:3] == ["--python", "{fpc_cli}", "--"]
        args = parser.parse_args(p["args"][3:])
        assert args.command == "render-dataset" and args.shard == f"{i}/3"
        assert (args.samples, args.seed, args.engine, args.identities) == (10, 4, "cycles", "A,B")
        assert args.out == f"/farm/ds_shards/shard-{i}-of-3"
        shard_dirs.append(args.out)
    merged, sheet = (parser.parse_args(c["parameters"]["args"][3:]) for c in merge["commands"])
    assert merged.command == "merge-dataset" and merged.out == "/farm/ds"
    assert merged.shards == shard_dirs
    assert (
        sheet.command == "dataset-sheet"
        and sheet.out == "/farm/ds_shards/framing.png"
        and sheet.overwrite
    )
    names = [t["name"] for t in _compile(tmp_path, shards=10)["tasks"]]
    assert names[0] == "render-shard-01-of-10" and len(names) == 11  # folders sort in order


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"shards": 11}, "shards (11) must not exceed samples (10)"),
        ({"shards": 0}, "shards must be a whole number of at least 1"),
        ({"dataset_dir": "//ds"}, "dataset_dir must be an absolute folder"),
    ],
)
def test_compile_job_refuses_bad_settings(tmp_path, settings, message):
    assert message in _compile(tmp_path, **settings)["error"]
