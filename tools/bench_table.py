#!/usr/bin/env python3
"""Prints the JSONL of benches/peer_case.rs and ../shared/anchors/bench_peers.py as one table."""
import json
import sys

rows = []
for path in sys.argv[1:]:
    for line in open(path):
        r = json.loads(line)
        if r.get('median_ms') is None:
            continue
        acc = r.get('accuracy', r)
        err = ''
        if 'rot_err_deg' in acc:
            err = f"{acc['rot_err_deg']:.4f} deg / {acc['trans_err_mm']:.4f} mm"
        if 'table_recall' in r:
            err = f"table recall {r['table_recall']:.4f}"
        what = r['op'] + (f" [{r['level']}]" if r.get('level') else '') + (f" [{r['input']}]" if r.get('input') else '')
        rows.append((r['lib'], what, r['threads'], r['median_ms'], err))
print(f"| lib | operation | threads | median ms | accuracy |\n| --- | --- | --- | --- | --- |")
for lib, what, t, ms, err in sorted(rows, key=lambda x: (x[2], x[1], x[0])):
    print(f"| {lib} | {what} | {t} | {ms:.1f} | {err} |")
