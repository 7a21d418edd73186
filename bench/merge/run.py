#!/usr/bin/env python3
"""Benchmark of the depth-first merge pass (issue 6, item 3).

Builds production5 (texture: rebuild, the default, and texture: downscale) and the Mars 3D Tiles
set with and without the merge pass, converts production5 as is (`citylod convert`, ContextCapture's
own pyramid), checks every tileset (`citylod check`), flies the viewer's scripted camera path in
headless Chromium (tests/viewer/browser_test.mjs: 3d-tiles-renderer, error target 16) and records
the tiles and bytes fetched until the view at the end of the path is complete. Writes
bench/merge/RESULTS.md (machine, date, table) and bench/merge/results.json.

  python3 bench/merge/run.py [--build-dir build] [--data ../shared/data] [--work /tmp/citylod-bench-merge]
"""
import argparse
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
SRC = os.path.abspath(os.path.join(HERE, '..', '..'))


def sh(cmd, log):
    with open(log, 'w') as f:
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=SRC)
    return r.returncode


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--build-dir', default=os.path.join(SRC, 'build'))
    ap.add_argument('--data', default=os.environ.get('CITYLOD_DATA_DIR', os.path.join(SRC, '..', 'shared', 'data')))
    ap.add_argument('--work', default='/tmp/citylod-bench-merge')
    ap.add_argument('--error-target', default='16')
    a = ap.parse_args()
    cli = os.path.join(a.build_dir, 'bin', 'citylod')
    serve = os.path.join(a.build_dir, 'bin', 'serve_for_test')
    for b in (cli, serve):
        if not os.path.exists(b):
            sys.exit(f'{b} missing: build the targets citylod and serve_for_test')
    p5 = os.path.join(os.path.abspath(a.data), 'cc-osgb-production5')
    mars = os.path.join(os.path.abspath(a.data), 'mars-jpl-landform-3dtiles', 'tileset.json')
    shutil.rmtree(a.work, ignore_errors=True)
    os.makedirs(a.work)

    # (name, dataset, input, extra yaml or None for `citylod convert`)
    runs = [
        ('p5-convert', 'production5', p5, None),
        ('p5-rebuild-off', 'production5', p5, 'merge: {enabled: false}\n'),
        ('p5-rebuild-on', 'production5', p5, ''),
        ('p5-downscale-off', 'production5', p5, 'lod: {texture: downscale}\nmerge: {enabled: false}\n'),
        ('p5-downscale-on', 'production5', p5, 'lod: {texture: downscale}\n'),
        ('mars-off', 'mars', mars, 'merge: {enabled: false}\n'),
        ('mars-on', 'mars', mars, ''),
    ]
    results = []
    for name, dataset, inp, extra in runs:
        out = os.path.join(a.work, name)
        log = os.path.join(a.work, name + '.log')
        if extra is None:
            cmd = [cli, 'convert', inp, out]
        else:
            cfg = os.path.join(a.work, name + '.yaml')
            with open(cfg, 'w') as f:
                f.write(f"input: '{inp}'\noutput: '{out}'\n{extra}")
            cmd = [cli, 'build', '-c', cfg]
        print('build', name, flush=True)
        rc = sh(cmd, log)
        if rc != 0:
            sys.exit(f'{name}: {" ".join(cmd)} failed ({rc}), see {log}')
        chk = sh([cli, 'check', os.path.join(out, 'tileset.json')], os.path.join(a.work, name + '.check.log'))
        view = os.path.join(a.work, name + '.view.json')
        print('view', name, flush=True)
        sh(['node', os.path.join(SRC, 'tests', 'viewer', 'browser_test.mjs'), '--serve', serve, '--tileset', out,
            '--name', name, '--out', view, '--error-target', a.error_target, '--validate-all', '0'],
           os.path.join(a.work, name + '.view.log'))
        v = json.load(open(view))
        files = [os.path.join(d, f) for d, _, fs in os.walk(os.path.join(out, 'tiles')) for f in fs]
        sizes = sorted(os.path.getsize(f) for f in files)
        ts = json.load(open(os.path.join(out, 'tileset.json')))

        def depth(t):
            return 1 + max([depth(c) for c in t.get('children', [])] or [0])

        def count(t):
            return 1 + sum(count(c) for c in t.get('children', []))
        r = {'name': name, 'dataset': dataset, 'check_ok': chk == 0, 'viewer_ok': v['ok'], 'problems': v['problems'],
             'nodes': count(ts['root']), 'levels': depth(ts['root']), 'contents': len(sizes), 'bytes': sum(sizes),
             'mean_bytes': sum(sizes) / len(sizes) if sizes else 0,
             'median_bytes': (sizes[len(sizes) // 2] if len(sizes) % 2 else (sizes[len(sizes) // 2 - 1] + sizes[len(sizes) // 2]) / 2) if sizes else 0,
             'path_requests': v['pathComplete']['requests'], 'path_bytes': v['pathComplete']['bytes'],
             'tileset_json_bytes': os.path.getsize(os.path.join(out, 'tileset.json'))}
        rep = os.path.join(out, 'report.json')
        if os.path.exists(rep):
            m = json.load(open(rep)).get('merge')
            if m:
                r['merges'] = m['merges']
        results.append(r)
        print(json.dumps(r), flush=True)

    json.dump(results, open(os.path.join(HERE, 'results.json'), 'w'), indent=2)
    cpu = ''
    try:
        cpu = next(l.split(':', 1)[1].strip() for l in open('/proc/cpuinfo') if l.startswith('model name'))
    except Exception:
        pass
    chrome = subprocess.run(['chromium', '--version'], capture_output=True, text=True).stdout.strip()
    lines = [
        '# Merge pass benchmark (generated by `python3 bench/merge/run.py`)', '',
        f'Machine: {cpu}, {os.cpu_count()} logical CPUs, {platform.platform()}; {chrome}, SwiftShader WebGL. '
        f'Date: {datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")}.', '',
        'Tiles and bytes fetched: `tests/viewer/browser_test.mjs` (3d-tiles-renderer, 1280x720, error target '
        f'{a.error_target}), the viewer\'s scripted camera path (`defaultPath()` in tools/viewer/main.js) from the '
        'first view until the view at its end is complete; requests to `/tiles/` (tileset.json included), '
        'response body bytes. Nodes/levels: of tileset.json; bytes, mean/median: content files.', '',
        '| build | merges | nodes | levels | content bytes | mean B/tile | median B/tile | tiles fetched | bytes fetched | check | viewer |',
        '|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---|',
    ]
    for r in results:
        lines.append(f"| {r['name']} | {r.get('merges', '-')} | {r['nodes']} | {r['levels']} | {r['bytes']:,} | "
                     f"{r['mean_bytes']:,.0f} | {r['median_bytes']:,.0f} | {r['path_requests']} | {r['path_bytes']:,} | "
                     f"{'ok' if r['check_ok'] else 'FAIL'} | {'ok' if r['viewer_ok'] else 'FAIL'} |")
    for r in results:
        if not r['viewer_ok']:
            lines.append(f"- {r['name']}: viewer test problems: {'; '.join(r['problems'])} "
                         f"(see {a.work}/{r['name']}.view.json; a net::ERR_ABORTED request is a download the "
                         "renderer cancelled mid-flight, not a bad tile)")
    lines += ['', 'Builds: `citylod build -c <yaml>` with the default `merge:` section (on) or `merge: {enabled: false}`; '
              '`p5-convert` is `citylod convert` (ContextCapture\'s own pyramid, as is). Configs and logs in the '
              f'work folder ({a.work}).', '']
    open(os.path.join(HERE, 'RESULTS.md'), 'w').write('\n'.join(lines))
    print('\n'.join(lines))


if __name__ == '__main__':
    main()
