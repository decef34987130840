"""plot_results.py: the statistics it reports, and byte-for-byte reproducible outputs."""

import os

import plot_results


def write_run(root, name, rows, max_timesteps=20):
    folder = os.path.join(root, name, "results")
    os.makedirs(folder)
    prefix = os.path.join(folder, "TD3_AntBulletEnv-v0_0")
    with open(prefix + ".csv", "w") as f:
        f.write("timesteps,avg_reward,wall_seconds\n" + "".join(f"{s},{r},{w}\n" for s, r, w in rows))
    with open(prefix + ".log", "w") as f:
        f.write(f"# td3_ant.py ...\n# env=AntBulletEnv-v0 seed=0 max_timesteps={max_timesteps}\n")


def test_statistics_and_reproducible_files(tmp_path):
    runs = str(tmp_path / "runs")
    write_run(runs, "td3_seed0", [(0, 1.0, 0.1), (10, 2500.0, 60.0), (20, 2100.0, 120.0)])
    write_run(runs, "td3_seed1", [(0, 3.0, 0.1), (10, 1500.0, 60.0), (20, 1900.0, 90.0)])
    write_run(runs, "ddpg_seed0", [(0, 0.0, 0.1), (10, 800.0, 50.0)])  # still running: 10 of 20 steps
    write_run(runs, "td3_seed2", [(0, 0.0, 0.1)])  # running: listed, not counted in the TD3 mean
    long = [(i, 100.0 * i, 1.0) for i in range(15)] + [(20, 0.0, 2.0)]  # last 10: steps 6..14 and 20
    write_run(runs, "nodelay_seed0", long)
    write_run(runs, "notwin_seed0", [(0, 0.0, 0.1), (10, 1200.0, 50.0), (20, 1100.0, 100.0)])
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{plot_results.MARK_START}\nold\n{plot_results.MARK_END}\nrest\n")
    out = str(tmp_path / "out")
    assert plot_results.main(["--runs", runs, "--out", out, "--readme", str(readme)]) == 0
    summary = open(os.path.join(out, "summary.md")).read()
    assert "| td3_seed0 | 20 | 2500.00 (10) | 2100.00 | 1533.67 | 10 | 2.0 min |" in summary
    assert "| td3_seed1 | 20 | 1900.00 (20) | 1900.00 | 1134.33 | - | 1.5 min |" in summary
    assert "| ddpg_seed0 | 10 (running, of 20) | 800.00 (10) |" in summary
    assert "| td3_seed2 | 0 (running, of 20) |" in summary
    assert (
        "| TD3 (the paper's setting) | 2 (+1 running, not counted) | 2200.00 +- 424.26 | 2000.00 +- 141.42 | 1334.00 +- 282.37 | 1/2 runs, mean step 10 |"
        in summary
    )
    assert (
        "| DDPG-style (`--policy DDPG`: one critic, no smoothing, no delay) | 0 (all still running) | 800.00 so far | 800.00 so far | 400.00 so far | 0/1 runs |"
        in summary
    )
    assert (
        "| no twin critic (`--no-twin`) | 1 | 1200.00 | 1100.00 | 766.67 | 0/1 runs |" in summary
    )  # no "+- 0.00"
    assert "| nodelay_seed0 | 20 | 1400.00 (14) | 0.00 | 900.00 |" in summary  # (600+...+1400+0)/10
    assert "| the paper (one seed) | 1 | 2364.48 (near step 450,323) | 2271.71 | - | - |" in summary
    text = readme.read_text()
    assert (
        text.startswith("intro\n") and text.endswith("rest\n") and "old" not in text and "td3_seed1" in text
    )
    from PIL import Image

    assert Image.open(os.path.join(out, "ablations.png")).size == (
        3 * 440,
        340,
    )  # one panel per ablation: 3 here
    first = {
        n: open(os.path.join(out, n), "rb").read() for n in ("summary.md", "ant_td3.png", "ablations.png")
    }
    assert plot_results.main(["--runs", runs, "--out", out, "--readme", str(readme)]) == 0
    assert {n: open(os.path.join(out, n), "rb").read() for n in first} == first


def test_no_runs_is_an_error(tmp_path, capsys):
    assert plot_results.main(["--runs", str(tmp_path), "--out", str(tmp_path / "o"), "--readme", "none"]) == 2
    assert "no run CSVs" in capsys.readouterr().err


def test_one_run_picture_from_its_csvs(tmp_path):
    write_run(str(tmp_path), "td3_seed0", [(0, 1.0, 0.1), (10, 25.0, 6.0), (20, 21.0, 12.0)])
    prefix = tmp_path / "td3_seed0" / "results" / "TD3_AntBulletEnv-v0_0"
    with open(f"{prefix}_train.csv", "w") as f:
        f.write(
            "timesteps,critic_loss,actor_loss,q_mean,steps_per_s\n0,,,,\n10,0.5,-1.0,1.0,100.0\n20,0.4,-2.0,2.0,90.0\n"
        )
    assert plot_results.main(["--run", str(tmp_path / "td3_seed0")]) == 0
    from PIL import Image

    assert Image.open(f"{prefix}.png").size == (800, 750)  # three panels: evaluations, critic loss, Q
    assert plot_results.main(["--run", str(tmp_path / "nothing")]) == 2
