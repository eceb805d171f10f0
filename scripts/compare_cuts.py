"""Cut detection compared: pitchcam's against PySceneDetect's, on clips with ground truth.

Called by scripts/compare-cuts, inside the virtual environment scripts/python-env makes.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

from scenedetect import AdaptiveDetector, ContentDetector, SceneManager, open_video


def truth_cuts(truth_path):
    cuts = []
    with open(truth_path) as f:
        for line in f:
            if line.strip():
                t = json.loads(line)
                if t["cut"]:
                    cuts.append(t["frame"])
    return cuts


def score(found, truth):
    """Precision, recall and F1; a found cut within one frame of a true one is a hit."""
    taken = [False] * len(found)
    hits = 0
    for t in truth:
        for j, f in enumerate(found):
            if not taken[j] and abs(f - t) <= 1:
                taken[j] = True
                hits += 1
                break
    precision = hits / len(found) if found else 1.0
    recall = hits / len(truth) if truth else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"found": len(found), "hits": hits, "precision": precision, "recall": recall, "f1": f1}


def scenedetect_cuts(video_path, detector):
    video = open_video(video_path)
    manager = SceneManager()
    manager.add_detector(detector)
    manager.detect_scenes(video, show_progress=False)
    # A scene's first frame is where the cut lands; the first scene starts the clip.
    frame = lambda t: t.frame_num if hasattr(t, "frame_num") else t.get_frames()
    return [frame(start) for start, _ in manager.get_scene_list()[1:]]


def pitchcam_cuts(pitchcam, video_path, truth_path):
    with tempfile.TemporaryDirectory() as tmp:
        series = os.path.join(tmp, "series.csv")
        subprocess.run(
            [pitchcam, "vision", "eval", "--video", video_path, "--truth", truth_path,
             "--series", series],
            check=True, stdout=subprocess.DEVNULL)
        cuts = []
        with open(series) as f:
            header = f.readline().strip().split(",")
            frame_col, cut_col = header.index("frame"), header.index("cut")
            for line in f:
                cols = line.strip().split(",")
                if cols[cut_col] == "1":
                    cuts.append(int(cols[frame_col]))
        return cuts


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pitchcam", required=True)
    parser.add_argument("--json", help="write the table as JSON here too")
    parser.add_argument("clips", nargs="+")
    args = parser.parse_args()
    methods = {
        "pitchcam": lambda v, t: pitchcam_cuts(args.pitchcam, v, t),
        "ContentDetector": lambda v, t: scenedetect_cuts(v, ContentDetector()),
        "AdaptiveDetector": lambda v, t: scenedetect_cuts(v, AdaptiveDetector()),
    }
    totals = {name: {"found": [], "truth": []} for name in methods}
    rows = []
    offset = 0
    for clip in args.clips:
        truth_path = os.path.splitext(clip)[0] + ".truth.jsonl"
        if not os.path.isfile(truth_path):
            sys.exit(f"compare-cuts: no ground truth {truth_path} beside {clip}")
        truth = truth_cuts(truth_path)
        for name, method in methods.items():
            found = method(clip, truth_path)
            s = score(found, truth)
            rows.append({"clip": os.path.basename(clip), "method": name, "cuts": len(truth), **s})
            # Pool the clips by shifting frame numbers apart.
            totals[name]["found"] += [f + offset for f in found]
            totals[name]["truth"] += [t + offset for t in truth]
        offset += 10_000_000
    for name in methods:
        s = score(totals[name]["found"], totals[name]["truth"])
        rows.append({"clip": "all", "method": name, "cuts": len(totals[name]["truth"]), **s})
    print(f"{'clip':<24} {'method':<17} {'cuts':>5} {'found':>6} {'hits':>5} "
          f"{'precision':>9} {'recall':>7} {'F1':>6}")
    for r in rows:
        print(f"{r['clip']:<24} {r['method']:<17} {r['cuts']:>5} {r['found']:>6} {r['hits']:>5} "
              f"{r['precision']:>9.3f} {r['recall']:>7.3f} {r['f1']:>6.3f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
