"""Benchmark tools: the MuJoCo peer of `musclegait bench`, the per-observation overhead, batching
across scenarios (`python -m optimize.bench.scenarios`), run-file sizes
(`python -m optimize.bench.sizes`) and a command's start (`python -m optimize.bench.startup`)."""
