// SPDX-License-Identifier: GPL-3.0-or-later
//
// Flamenco 3 job type: render an FPC training dataset as N shard tasks (one
// `fpc render-dataset --shard I/N` each, any worker, any order) and one merge
// task that runs when every shard is done (`fpc merge-dataset`, then a
// contact sheet of the framing). The merged dataset is the one a single
// machine renders with the same settings. See docs/farm.md.
//
// Install: copy this file into the Manager's `scripts/` folder (beside the
// flamenco-manager executable) and define the Manager variable `fpc_cli` (the
// path of fpc_addon/cli/main.py of the FPC extension on the workers).

const JOB_TYPE = {
  label: "FPC Render Dataset",
  description: "Render FPC training images of every identity rig in N shards, then merge them",
  settings: [
    // Where the dataset goes (a folder every worker can write, as seen by the workers).
    {
      key: "dataset_dir",
      type: "string",
      subtype: "dir_path",
      required: true,
      eval: "bpy.path.abspath(C.scene.fpc_dataset.output_dir)",
      evalInfo: { showLinkButton: true, description: "The Dataset panel's output folder" },
      description: "Final dataset folder; the shards go to a sibling folder <name>_shards",
    },
    {
      key: "shards",
      type: "int32",
      default: 8,
      propargs: { min: 1, max: 1000 },
      description: "Number of shard tasks (at most the number of samples)",
    },
    // The render parameters, as on `fpc render-dataset` (defaults from the Dataset panel).
    { key: "samples", type: "int32", default: 2000, eval: "C.scene.fpc_dataset.samples",
      propargs: { min: 1 }, description: "Augmented poses S" },
    { key: "size", type: "int32", default: 256, eval: "C.scene.fpc_dataset.size",
      propargs: { min: 32, max: 4096 }, description: "Image side in pixels" },
    { key: "engine", type: "string", default: "workbench", choices: ["workbench", "cycles"],
      description: "Render engine" },
    { key: "cycles_samples", type: "int32", default: 16, propargs: { min: 1 },
      description: "Cycles samples per pixel (engine cycles)" },
    { key: "seed", type: "int32", default: 0, eval: "C.scene.fpc_dataset.seed",
      description: "Augmentation seed" },
    { key: "noise", type: "float", default: 0.15, eval: "C.scene.fpc_dataset.noise",
      description: "U(-noise, noise) added to the used weights" },
    { key: "mirror_probability", type: "float", default: 0.5,
      eval: "C.scene.fpc_dataset.mirror_probability", description: "Mirroring probability" },
    { key: "poses", type: "string", default: "builtin",
      description: "Pose library: builtin, an Action name or an absolute .json path" },
    { key: "identities", type: "string", default: "",
      description: "Comma-separated identity objects (empty: every matching mesh)" },
    { key: "target", type: "string", default: "", description: "Target rig object (empty: automatic)" },
    // Filled in automatically.
    { key: "blendfile", type: "string", required: true, visible: "web",
      description: "Path of the .blend with the rigs" },
    { key: "fpc_cli", type: "string", default: "{fpc_cli}", visible: "web",
      description: "fpc_addon/cli/main.py of the FPC extension on the workers" },
    { key: "blender_cmd", type: "string", default: "{blender}", visible: "hidden" },
    { key: "blender_args", type: "string", default: "{blenderArgs}", visible: "hidden" },
  ],
};

function compileJob(job) {
  const s = job.settings;
  const count = Number(s.shards);
  const samples = Number(s.samples);
  if (!(count >= 1) || count !== Math.floor(count)) {
    throw `shards must be a whole number of at least 1, not ${s.shards}`;
  }
  if (count > samples) {
    throw `shards (${count}) must not exceed samples (${samples}): every shard renders at least one`;
  }
  const datasetDir = String(s.dataset_dir || "").replace(/[\\/]+$/, "");
  if (!datasetDir || datasetDir.startsWith("//")) {
    throw `dataset_dir must be an absolute folder the workers can reach, not "${s.dataset_dir}"`;
  }
  const shardRoot = `${datasetDir}_shards`;
  const renderArgs = fpcRenderArgs(s);
  const shardDirs = [];
  const renderTasks = [];
  for (let i = 1; i <= count; i++) {
    const label = `${pad(i, count)}-of-${count}`;
    const dir = path.join(shardRoot, `shard-${label}`);
    const task = author.Task(`render-shard-${label}`, "blender");
    task.addCommand(
      blenderCommand(
        s,
        s.blendfile,
        ["render-dataset", "--out", dir, "--shard", `${i}/${count}`].concat(renderArgs),
      ),
    );
    job.addTask(task);
    renderTasks.push(task);
    shardDirs.push(dir);
  }
  const merge = author.Task("merge-dataset", "blender");
  merge.addCommand(blenderCommand(s, s.blendfile, ["merge-dataset", datasetDir].concat(shardDirs)));
  merge.addCommand(
    blenderCommand(s, s.blendfile, [
      // The job's own sheet: a re-run of the merge task replaces it.
      "dataset-sheet", datasetDir, "--out", path.join(shardRoot, "framing.png"), "--overwrite",
    ]),
  );
  for (const task of renderTasks) {
    merge.addDependency(task);
  }
  job.addTask(merge);
}

// The render-dataset options every shard shares (the same on every worker).
function fpcRenderArgs(s) {
  const args = [
    "--samples", String(s.samples),
    "--size", String(s.size),
    "--engine", String(s.engine),
    "--cycles-samples", String(s.cycles_samples),
    "--seed", String(s.seed),
    "--noise", String(s.noise),
    "--mirror-probability", String(s.mirror_probability),
    "--poses", String(s.poses || "builtin"),
  ];
  if (s.identities) args.push("--identities", String(s.identities));
  if (s.target) args.push("--target", String(s.target));
  return args;
}

// Blender in the background with the .blend open, running the FPC command line.
function blenderCommand(s, blendfile, fpcArgs) {
  return author.Command("blender-render", {
    exe: s.blender_cmd || "{blender}",
    exeArgs: s.blender_args || "{blenderArgs}",
    argsBefore: [],
    blendfile: blendfile,
    args: ["--python", s.fpc_cli || "{fpc_cli}", "--"].concat(fpcArgs),
  });
}

// Zero-padded shard number, as wide as the count (so folders sort in order).
function pad(i, count) {
  let text = String(i);
  while (text.length < String(count).length) text = "0" + text;
  return text;
}
