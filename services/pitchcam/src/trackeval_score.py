"""Scores MOTChallenge-format tracks with TrackEval (PyPI `trackeval`), as
`pitchcam tracking eval` writes them:

    ROOT/gt/SEQ/gt/gt.txt               ground truth
    ROOT/trackers/NAME/data/SEQ.txt     one tracker's output, for each NAME given

Usage: python trackeval_score.py ROOT SEQ FRAMES NAME [NAME ...]
Prints one JSON object: {NAME: {"hota", "deta", "assa", "mota", "idf1", "id_switches",
"fragmentations", "gt_ids", "tracker_ids"}} with fractions in 0..1. HOTA, DetA and AssA are
TrackEval's means over its 19 localisation thresholds.
"""

import contextlib
import io
import json
import sys

import numpy as np
import trackeval


def main() -> None:
    root, seq, frames, names = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
    dataset_config = trackeval.datasets.MotChallenge2DBox.get_default_dataset_config()
    dataset_config.update(
        {
            "GT_FOLDER": f"{root}/gt",
            "TRACKERS_FOLDER": f"{root}/trackers",
            "TRACKERS_TO_EVAL": names,
            "SEQ_INFO": {seq: frames},
            "SKIP_SPLIT_FOL": True,
            "DO_PREPROC": False,
            "PRINT_CONFIG": False,
        }
    )
    eval_config = trackeval.Evaluator.get_default_eval_config()
    eval_config.update(
        {
            "USE_PARALLEL": False,
            "PRINT_RESULTS": False,
            "PRINT_CONFIG": False,
            "TIME_PROGRESS": False,
            "OUTPUT_SUMMARY": False,
            "OUTPUT_DETAILED": False,
            "PLOT_CURVES": False,
            "OUTPUT_EMPTY_CLASSES": False,
        }
    )
    metrics = [
        trackeval.metrics.HOTA(),
        trackeval.metrics.CLEAR({"PRINT_CONFIG": False}),
        trackeval.metrics.Identity({"PRINT_CONFIG": False}),
    ]
    evaluator = trackeval.Evaluator(eval_config)
    # TrackEval prints its progress on stdout: keep stdout for the JSON.
    with contextlib.redirect_stdout(io.StringIO()) as chatter:
        results, messages = evaluator.evaluate(
            [trackeval.datasets.MotChallenge2DBox(dataset_config)], metrics
        )
    sys.stderr.write(chatter.getvalue())
    out = {}
    for name in names:
        by_dataset = results["MotChallenge2DBox"]
        if name not in by_dataset:
            raise SystemExit(f"trackeval returned nothing for {name}: {messages}")
        r = by_dataset[name][seq]["pedestrian"]
        out[name] = {
            "hota": float(np.mean(r["HOTA"]["HOTA"])),
            "deta": float(np.mean(r["HOTA"]["DetA"])),
            "assa": float(np.mean(r["HOTA"]["AssA"])),
            "mota": float(r["CLEAR"]["MOTA"]),
            "idf1": float(r["Identity"]["IDF1"]),
            "id_switches": int(r["CLEAR"]["IDSW"]),
            "fragmentations": int(r["CLEAR"]["Frag"]),
            "gt_ids": int(r["Count"]["GT_IDs"]),
            "tracker_ids": int(r["Count"]["IDs"]),
        }
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
