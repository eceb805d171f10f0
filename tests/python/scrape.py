"""Scrapes a pitchcam /metrics page and parses it with the Prometheus Python client's
OpenMetrics parser (PyPI prometheus-client). Prints one JSON object: {"families": {name:
type}, "samples": [[name, labels, value], ...]}. Fails on a page the parser refuses.

Usage: python scrape.py URL
"""

import json
import sys
import urllib.request

from prometheus_client.openmetrics.parser import text_string_to_metric_families


def main() -> None:
    with urllib.request.urlopen(sys.argv[1], timeout=10) as response:
        content_type = response.headers.get("Content-Type", "")
        text = response.read().decode("utf-8")
    families = {}
    samples = []
    for family in text_string_to_metric_families(text):
        families[family.name] = family.type
        for s in family.samples:
            samples.append([s.name, s.labels, s.value])
    json.dump({"content_type": content_type, "families": families, "samples": samples}, sys.stdout)


if __name__ == "__main__":
    main()
