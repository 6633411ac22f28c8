"""The project's comparison home: suites, the runner that runs them, the report, speed benchmarks, diagnostics.

    suites/          what to compare, on what, how long (YAML; benchmarks/suite.py checks every field)
    run.py           the runner: python -m benchmarks.run SUITE --out DIR (resumable, shared stages)
    suite.py         parses a suite; the methods are those of the registry (dcmrl_agent.list_methods())
    stages.py        a suite's stage graph, each stage's command and the one function that runs it
    stages_baselines.py the stage commands of the baselines' meta-training family (PEARL's three, MTRL)
    report/          python -m benchmarks.report OUT: tables, plots, MANIFEST.json (scoring: dcmrl_agent.scoring)
    perf/            speed benchmarks (bench_*.py; their JSON under docs/benchmarks/)
    diagnostics/     the compute study's report, the context probe, the frozen-context meta-test, the kitchen skill replay
"""
