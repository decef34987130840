#!/usr/bin/env python3
"""Run records (results/<run>.json) for committed runs made before td3_ant.py wrote them, derived from
each run's CSVs and log, once, and marked so.

    python benchmarks/derive_records.py results/runs/*/    # writes a record where a run has none

A derived record has the fields td3_ant.py's records have, as far as the files say them: the config from
the log's settings line, the steps and evaluations from the CSVs, the CPU from the log's `# cpu:` line
where it has one, and the script by the sha256 its log's first line gives (`script_sha256` null where it
gives none). Its `derived` field says what it was made from. A run that has a record is left alone.
"""

import ast
import json
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import plumbing  # noqa: E402

FIRST_LINE = re.compile(r"# td3_ant\.py \(sha256 (\w+)\) (\S+): torch (\S+),")


def value(text: str):
    """A setting of the log's line as the config held it: a number, a bool, a tuple of sizes, or text."""
    try:
        parsed = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text
    return list(parsed) if isinstance(parsed, tuple) else parsed


def derived_record(prefix: str) -> dict:
    """The record of the run whose results files are <prefix>.csv, _train.csv and .log."""
    evaluations, train = plumbing.read_csvs(prefix)
    with open(prefix + ".log") as f:
        log = f.read().splitlines()
    first = FIRST_LINE.match(log[0]) if log else None
    settings = next(x for x in log if x.startswith("# env="))
    config = {k: value(v) for k, v in re.findall(r"(\w+)=(\([^)]*\)|\S*)", settings[2:])}
    cpu = next((x.removeprefix("# cpu: ") for x in log if x.startswith("# cpu: ")), None)
    facts = plumbing.machine_of_prose({"cpu": cpu}) if cpu else {}
    facts |= {"libraries": {"torch": first[3]} if first else {}, "script_sha256": first[1] if first else None}
    last = evaluations[-1]
    steps, target = last["timesteps"], config["max_timesteps"]
    made_by = (
        f"td3_ant.py sha256:{first[1]}, as its log's first line gives" if first else "the log gives none"
    )
    return {
        "format": "td3_ant-run-v2",
        "derived": {
            "from": [
                os.path.basename(prefix) + x
                for x in (".csv", "_train.csv", ".log")
                if os.path.exists(prefix + x)
            ],
            "by": "benchmarks/derive_records.py",
            "script": made_by,
        },
        "name": os.path.basename(prefix),
        "status": "finished" if steps >= target else "unknown",
        "reason": "",
        "steps": steps,
        "max_timesteps": target,
        "evaluations": len(evaluations),
        "last_evaluation": last,
        "checkpoint": None,
        "steps_per_s": train[-1]["steps_per_s"] if train else None,
        "elapsed": last["wall_seconds"],
        "config": config,
        **facts,
        "machines": [{"from_step": 0, **facts}],
    }


def main(argv: list[str] | None = None) -> int:
    for folder in sys.argv[1:] if argv is None else argv:
        results = os.path.join(folder, "results")
        for name in sorted(
            f[: -len(".csv")]
            for f in os.listdir(results)
            if f.endswith(".csv") and not f.endswith("_train.csv")
        ):
            prefix = os.path.join(results, name)
            if os.path.exists(prefix + ".json"):
                continue
            text = json.dumps(derived_record(prefix), indent=1).encode() + b"\n"
            plumbing.atomic_write(prefix + ".json", lambda f, text=text: f.write(text))
            print(f"wrote {prefix}.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
