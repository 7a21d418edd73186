// Structure check of the source tree (issue 22 item 5, "the house"). Reads the C++ / CUDA sources
// of engine/, stages/, storage/ and tools/ and reports every violation of:
//
//   core-only-core     engine/core/ includes nothing of the project outside engine/core/
//   engine-core-only   stages/ and storage/ include from engine/ only engine/core/
//   no-stage-storage   stages/ never include storage/
//   no-engine-tools    engine/ (engine/core/ too) never includes tools/
//   no-cycle           no include cycle between the project's libraries
//   function-length    no function longer than 200 lines, outside CUDA files (.cu, .cuh)
//
// Libraries, by folder: engine/core, engine (the rest of engine/), each stages/<x>, storage, each
// tools/<x>. An include is the project's when its path names a file under the root ("engine/...",
// as the tree spells them) or next to the including file; anything else (<vector>, <tbb/...>,
// Eigen, ...) is the standard or a third-party library and ignored. The library graph has an edge
// A -> B when a file of A includes a file of B; a cycle is a strongly connected component of more
// than one library, reported with one including file per edge inside it.
//
// Function length: lines from the line of a function body's opening brace to that of its closing
// brace, both counted. The scan, on the text with comments, string / character literals (raw
// strings too) and preprocessor lines blanked out, matches braces; at namespace scope and class
// scope a brace opens
//   - a namespace (also `extern "C"`) or a class / struct / union body: scanned further;
//   - an enum body, an initializer (`= {`, `x{...}`): skipped;
//   - a function body when the text since the previous `;`, `{` or `}` has balanced parentheses
//     and ends in `)` plus qualifiers (const, noexcept, override, final, &, &&, a trailing return
//     type), or is a constructor's member-initializer list (`) : a(x), b{y}`, whose member braces
//     are skipped): measured, and everything inside it (local classes, lambdas) belongs to it;
//   - anything else (a brace inside an unclosed parenthesis at namespace scope: a lambda passed to a
//     registration call): skipped, so such lambdas are not measured.
// Limits (documented, not worked around): macros that expand to function heads or that open braces
// are seen as written; a namespace-scope lambda or a function-like macro invocation followed by a
// brace without a `;` before it is not measured; #if branches are both scanned (a function split
// by #if/#else braces would be mis-matched: none in the tree). The self-test (--self-test) checks
// the scanner on small fixtures of each case.
//
// Known violations that other work fixes are listed in allowlist.txt, one a line with the issue
// item they belong to; the check fails on any violation not listed there AND on any listed one
// that no longer exists, so the list can only shrink.
//
// usage: node check_structure.mjs --root DIR --allow FILE [--max-lines N]
//        node check_structure.mjs --root DIR --functions PATH-PREFIX   (lists the functions measured)
//        node check_structure.mjs --self-test
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import {pathToFileURL} from 'node:url';

const SOURCE_DIRS = ['engine', 'stages', 'storage', 'tools'];
const SOURCE_EXT = new Set(['.h', '.hpp', '.cpp', '.cc', '.cu', '.cuh']);
const CUDA_EXT = new Set(['.cu', '.cuh']);

// ---------------------------------------------------------------------------------------------
// Source text

/// Blanks comments, string and character literals (quotes kept) and preprocessor lines;
/// newlines are kept so that offsets map to the same lines.
export function blank(src) {
  const out = src.split('');
  const n = src.length;
  let i = 0;
  const wipe = (a, b) => {
    for (let k = a; k < b; ++k) if (out[k] !== '\n') out[k] = ' ';
  };
  let lineStart = true;
  while (i < n) {
    const c = src[i];
    if (lineStart && c === '#') {
      // preprocessor line (with continuations); comments inside it are wiped with it
      let j = i;
      while (j < n && src[j] !== '\n') {
        if (src[j] === '\\' && src[j + 1] === '\n') j += 2;
        else ++j;
      }
      wipe(i, j);
      i = j;
      continue;
    }
    if (c === '\n') {
      lineStart = true;
      ++i;
      continue;
    }
    if (c !== ' ' && c !== '\t' && c !== '\r') lineStart = false;
    if (c === '/' && src[i + 1] === '/') {
      let j = i;
      while (j < n && src[j] !== '\n') ++j;
      wipe(i, j);
      i = j;
      continue;
    }
    if (c === '/' && src[i + 1] === '*') {
      const e = src.indexOf('*/', i + 2);
      const j = e < 0 ? n : e + 2;
      wipe(i, j);
      i = j;
      continue;
    }
    if (c === 'R' && src[i + 1] === '"' && !/[A-Za-z0-9_]/.test(src[i - 1] || ' ')) {
      const open = src.indexOf('(', i + 2);
      const delim = src.slice(i + 2, open);
      const close = src.indexOf(')' + delim + '"', open);
      const j = close < 0 ? n : close + delim.length + 2;
      wipe(i + 2, j - 1);
      i = j;
      continue;
    }
    if (c === '"' || (c === "'" && !/[0-9A-Fa-f]/.test(src[i - 1] || ' '))) {
      // a string or character literal (a ' after a hex digit is a digit separator: 1'000)
      let j = i + 1;
      while (j < n && src[j] !== c && src[j] !== '\n') j += src[j] === '\\' ? 2 : 1;
      wipe(i + 1, j);
      i = j + 1;
      continue;
    }
    ++i;
  }
  return out.join('');
}

function lineOf(lineStarts, offset) {
  let lo = 0, hi = lineStarts.length - 1;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (lineStarts[mid] <= offset) lo = mid;
    else hi = mid - 1;
  }
  return lo + 1;
}

/// Offset of the brace matching the `{` at `open` (text already blanked), or -1.
function matchBrace(text, open) {
  let depth = 0;
  for (let k = open; k < text.length; ++k) {
    if (text[k] === '{') ++depth;
    else if (text[k] === '}' && --depth === 0) return k;
  }
  return -1;
}

function parensBalanced(s) {
  let d = 0;
  for (const ch of s) {
    if (ch === '(') ++d;
    else if (ch === ')' && --d < 0) return false;
  }
  return d === 0;
}

/// Drops leading `template <...>` clauses (angle brackets matched).
function stripTemplates(head) {
  let h = head.trimStart();
  for (;;) {
    const m = /^template\s*</.exec(h);
    if (!m) return h;
    let d = 0, k = m[0].length - 1;
    for (; k < h.length; ++k) {
      if (h[k] === '<') ++d;
      else if (h[k] === '>' && --d === 0) break;
    }
    h = h.slice(k + 1).trimStart();
  }
}

/// The (qualified) name of the function whose head this is: the id before its first `(`.
function functionName(head) {
  const h = stripTemplates(head).replace(/\s+/g, ' ');
  const op = /((?:[A-Za-z_]\w*\s*::\s*)*operator\s*(?:\(\s*\)|[^\s(]+))\s*\(/.exec(h);
  if (op) return op[1].replace(/\s+/g, '');
  const p = h.indexOf('(');
  const before = (p < 0 ? h : h.slice(0, p)).trimEnd();
  const m = /((?:[A-Za-z_~][\w]*\s*(?:<[^()]*>)?\s*::\s*)*~?[A-Za-z_]\w*)$/.exec(before);
  return m ? m[1].replace(/\s+/g, '') : before.split(' ').pop() || '?';
}

/// The head with the insides of parentheses and template brackets of `template <...>` removed
/// (`f(int a = 1) const` -> `f() const`), for tests that must not look into parameter lists.
function depthZero(flat) {
  let d = 0, out = '';
  for (const ch of stripTemplates(flat)) {
    if (ch === '(') {
      if (d++ === 0) out += '(';
    } else if (ch === ')') {
      if (--d === 0) out += ')';
    } else if (d === 0) out += ch;
  }
  return out;
}

/// `class X`, `struct X : Base<T>`, `union U`, with template clauses: a class body follows.
function isClassHead(flat) {
  const h = stripTemplates(flat);
  if (!/^(?:class|struct|union)\b/.test(h)) return false;
  let noAngles = h;
  for (let prev = ''; prev !== noAngles;) {
    prev = noAngles;
    noAngles = noAngles.replace(/<[^<>]*>/g, '');
  }
  return !/[(=]/.test(noAngles);
}

const QUALIFIED_END =
  /\)\s*(?:(?:const|volatile|noexcept|override|final|mutable|&&|&|noexcept\s*\([^()]*\))\s*)*(?:->[^{};]*)?$/;

/// Functions of a source text: [{name, start, end, lines}] (lines of the body's braces).
export function scanFunctions(src) {
  const text = blank(src);
  const lineStarts = [0];
  for (let k = 0; k < text.length; ++k) if (text[k] === '\n') lineStarts.push(k + 1);
  const found = [];
  // Scans a namespace or class body in [from, to): heads accumulate since the last ; { }.
  const scope = (from, to) => {
    let headStart = from;
    let k = from;
    while (k < to) {
      const ch = text[k];
      if (ch === ';' || ch === '}') {
        headStart = k + 1;
        ++k;
        continue;
      }
      if (ch !== '{') {
        ++k;
        continue;
      }
      const head = text.slice(headStart, k);
      const flat = head.replace(/\s+/g, ' ').trim();
      const close = matchBrace(text, k);
      if (close < 0) return;  // unbalanced: give up on the rest of this scope
      const top = depthZero(flat);
      const initList = /\)\s*(?:noexcept\s*)?:(?!:)/.test(top) && parensBalanced(flat);
      if (/^(?:inline\s+)?namespace\b[^(){}=]*$/.test(flat) || /^extern\s*"\s*"$/.test(flat)) {
        scope(k + 1, close);  // namespace
        headStart = close + 1;
      } else if (isClassHead(flat)) {
        scope(k + 1, close);  // class body: its inline member functions are measured too
        headStart = close + 1;
      } else if (/^(?:typedef\s+)?enum\b/.test(stripTemplates(flat))) {
        headStart = close + 1;  // enum body
      } else if (initList && /[\w>]\s*$/.test(head)) {
        // a member initializer's braces inside a constructor's initializer list: part of the head
      } else if (parensBalanced(flat) && !/=/.test(top.replace(/operator\s*[^\s(]*/g, '')) &&
                 (QUALIFIED_END.test(flat) || (initList && /[)}]\s*$/.test(head)))) {
        const startLine = lineOf(lineStarts, k), endLine = lineOf(lineStarts, close);
        found.push({name: functionName(flat), start: startLine, end: endLine, lines: endLine - startLine + 1});
        headStart = close + 1;
      } else if (!parensBalanced(flat)) {
        // a brace inside an open parenthesis (a lambda argument at namespace scope): skipped,
        // the head goes on after it
      } else {
        headStart = close + 1;  // an initializer or something else: skipped
      }
      k = close + 1;
    }
  };
  scope(0, text.length);
  return found;
}

/// Project includes of a source text: [{path, line}] as spelled.
export function scanIncludes(src) {
  const out = [];
  const lines = src.split('\n');
  let inBlock = false;
  lines.forEach((l, i) => {
    let s = l;
    if (inBlock) {
      const e = s.indexOf('*/');
      if (e < 0) return;
      s = s.slice(e + 2);
      inBlock = false;
    }
    const m = /^\s*#\s*include\s*([<"])([^>"]+)[>"]/.exec(s);
    if (m) out.push({path: m[2], line: i + 1, quoted: m[1] === '"'});
    const b = s.lastIndexOf('/*');
    if (b >= 0 && s.indexOf('*/', b) < 0) inBlock = true;
  });
  return out;
}

// ---------------------------------------------------------------------------------------------
// Tree

function walk(root, rel, files) {
  const dir = path.join(root, rel);
  for (const e of fs.readdirSync(dir, {withFileTypes: true}).sort((a, b) => (a.name < b.name ? -1 : 1))) {
    if (e.name.startsWith('.') || e.name === 'node_modules') continue;
    const r = rel ? `${rel}/${e.name}` : e.name;
    if (e.isDirectory()) walk(root, r, files);
    else if (e.isFile() && SOURCE_EXT.has(path.extname(e.name))) files.push(r);
  }
}

/// The library a file (root-relative path) belongs to, or null outside the four folders.
export function libraryOf(rel) {
  const p = rel.split('/');
  if (p[0] === 'engine') return p[1] === 'core' && p.length > 2 ? 'engine/core' : 'engine';
  if (p[0] === 'storage') return 'storage';
  if ((p[0] === 'stages' || p[0] === 'tools') && p.length > 2) return `${p[0]}/${p[1]}`;
  if (p[0] === 'stages' || p[0] === 'tools') return p[0];
  return null;
}

function resolveInclude(root, fromRel, inc) {
  const candidates = [inc.path];
  if (inc.quoted) candidates.push(path.posix.join(path.posix.dirname(fromRel), inc.path));
  for (const c of candidates) {
    const norm = path.posix.normalize(c);
    if (norm.startsWith('..')) continue;
    const abs = path.join(root, norm);
    if (fs.existsSync(abs) && fs.statSync(abs).isFile()) return norm;
  }
  return null;  // the standard library or a third-party one
}

/// Strongly connected components of more than one node (Tarjan).
function cycles(nodes, edges) {
  let index = 0;
  const idx = new Map(), low = new Map(), on = new Set(), stack = [], out = [];
  const strong = (v) => {
    idx.set(v, index);
    low.set(v, index++);
    stack.push(v);
    on.add(v);
    for (const w of [...(edges.get(v) || new Map()).keys()].sort()) {
      if (!idx.has(w)) {
        strong(w);
        low.set(v, Math.min(low.get(v), low.get(w)));
      } else if (on.has(w)) low.set(v, Math.min(low.get(v), idx.get(w)));
    }
    if (low.get(v) === idx.get(v)) {
      const comp = [];
      let w;
      do {
        w = stack.pop();
        on.delete(w);
        comp.push(w);
      } while (w !== v);
      if (comp.length > 1) out.push(comp.sort());
    }
  };
  for (const v of [...nodes].sort()) if (!idx.has(v)) strong(v);
  return out;
}

export function check(root, maxLines) {
  const files = [];
  for (const d of SOURCE_DIRS) if (fs.existsSync(path.join(root, d))) walk(root, d, files);
  const violations = [];  // {key, detail}
  const edges = new Map();  // lib -> Map(lib -> [example "file -> included"])
  const libs = new Set();
  const functions = [];
  for (const rel of files) {
    const src = fs.readFileSync(path.join(root, rel), 'utf8');
    const from = libraryOf(rel);
    libs.add(from);
    for (const inc of scanIncludes(src)) {
      const target = resolveInclude(root, rel, inc);
      if (!target) continue;
      const to = libraryOf(target);
      if (!to) continue;  // tests/, bench/: not a library
      const where = `${rel}:${inc.line}`;
      const key = `include ${rel} -> ${target}`;
      if (from === 'engine/core' && to !== 'engine/core')
        violations.push({rule: 'core-only-core', key, detail: `${where}: engine/core includes ${target} (${to})`});
      if ((from.startsWith('stages') || from === 'storage') && to === 'engine')
        violations.push({rule: 'engine-core-only', key, detail: `${where}: ${from} includes ${target}, engine/ beyond engine/core`});
      if (from.startsWith('stages') && to === 'storage')
        violations.push({rule: 'no-stage-storage', key, detail: `${where}: ${from} includes ${target} (storage)`});
      if ((from === 'engine' || from === 'engine/core') && to.startsWith('tools'))
        violations.push({rule: 'no-engine-tools', key, detail: `${where}: ${from} includes ${target} (${to})`});
      if (from !== to) {
        if (!edges.has(from)) edges.set(from, new Map());
        const m = edges.get(from);
        if (!m.has(to)) m.set(to, []);
        m.get(to).push(`${rel} -> ${target}`);
      }
    }
    if (!CUDA_EXT.has(path.extname(rel)))
      for (const f of scanFunctions(src)) {
        functions.push({file: rel, ...f});
        if (f.lines > maxLines)
          violations.push({
            rule: 'function-length',
            key: `function ${rel} ${f.name}`,
            detail: `${rel}:${f.start}: ${f.name} ${f.lines} lines (> ${maxLines})`,
          });
      }
  }
  for (const comp of cycles(libs, edges)) {
    const inside = [];
    for (const a of comp)
      for (const b of comp) {
        const ex = edges.get(a)?.get(b);
        if (ex) inside.push(`${a} -> ${b} (${ex[0]}${ex.length > 1 ? `, +${ex.length - 1}` : ''})`);
      }
    violations.push({rule: 'no-cycle', key: `cycle ${comp.join(' ')}`, detail: `include cycle: ${inside.join('; ')}`});
  }
  for (const v of checkLayoutTable(root)) violations.push(v);
  // One entry per key (a file may include one header twice, or break two rules with one include).
  const byKey = new Map();
  for (const v of violations) {
    if (!byKey.has(v.key)) byKey.set(v.key, {key: v.key, rules: [], details: []});
    const e = byKey.get(v.key);
    if (!e.rules.includes(v.rule)) e.rules.push(v.rule);
    if (!e.details.includes(v.detail)) e.details.push(v.detail);
  }
  return {files: files.length, libraries: libs.size, violations: [...byKey.values()], functions, edges};
}

/// README.md's layout table against the tree: every folder it names exists; every top-level folder
/// of the house and every stage has its row; in the `engine/` and `tools/` rows every backticked
/// file stem (`tree_phase`) or folder (`serve/`) exists there.
export function checkLayoutTable(root) {
  const out = [];
  const readme = path.join(root, 'README.md');
  if (!fs.existsSync(readme)) return out;
  const text = fs.readFileSync(readme, 'utf8');
  const at = text.indexOf('\n## Layout');
  if (at < 0) return [{rule: 'layout', key: 'layout README.md has no "## Layout" section', detail: 'README.md: no layout table'}];
  const rows = new Map();  // folder -> row text
  for (const line of text.slice(at + 1).split('\n').slice(1)) {
    if (line.startsWith('## ')) break;
    const m = /^\|\s*`([^`]+)`\s*\|(.*)\|\s*$/.exec(line);
    if (m) rows.set(m[1].replace(/\/$/, ''), m[2]);
  }
  const isDir = (rel) => fs.existsSync(path.join(root, rel)) && fs.statSync(path.join(root, rel)).isDirectory();
  for (const folder of rows.keys())
    if (!isDir(folder))
      out.push({rule: 'layout', key: `layout row ${folder}`, detail: `README.md layout table: ${folder}/ is not in the tree`});
  const wanted = ['engine', 'engine/core', 'storage', 'tools', 'tests', 'bench', 'configs'];
  if (isDir('stages'))
    for (const d of fs.readdirSync(path.join(root, 'stages')).sort())
      if (isDir(`stages/${d}`)) wanted.push(`stages/${d}`);
  for (const w of wanted)
    if (isDir(w) && !rows.has(w))
      out.push({rule: 'layout', key: `layout missing ${w}`, detail: `README.md layout table: no row for ${w}/`});
  for (const base of ['engine', 'tools']) {
    const row = rows.get(base);
    if (!row) continue;
    for (const m of row.matchAll(/`([a-z_0-9]+)(\/)?`/g)) {
      const name = m[1];
      const ok = m[2]
        ? isDir(`${base}/${name}`)
        : ['.h', '.cpp'].some((e) => fs.existsSync(path.join(root, base, name + e))) || isDir(`${base}/${name}`);
      if (!ok)
        out.push({rule: 'layout', key: `layout ${base} names ${name}`,
                  detail: `README.md layout table, row ${base}/: \`${name}${m[2] ?? ''}\` is not in ${base}/`});
    }
  }
  return out;
}

/// allow-list lines: "<key> | <issue item>"; '#' comments and blank lines ignored.
export function readAllowList(file) {
  const entries = new Map();
  const errors = [];
  fs.readFileSync(file, 'utf8').split('\n').forEach((raw, i) => {
    const l = raw.trim();
    if (!l || l.startsWith('#')) return;
    const bar = l.indexOf('|');
    const key = (bar < 0 ? l : l.slice(0, bar)).trim().replace(/\s+/g, ' ');
    const why = bar < 0 ? '' : l.slice(bar + 1).trim();
    if (!/issue\s+\d+\s+item\s+\d+/.test(why))
      errors.push(`${file}:${i + 1}: an allow-list line needs "| issue N item M ...": ${l}`);
    if (entries.has(key)) errors.push(`${file}:${i + 1}: duplicate entry: ${key}`);
    entries.set(key, {why, line: i + 1});
  });
  return {entries, errors};
}

// ---------------------------------------------------------------------------------------------
// Self-test of the scanner

function selfTest() {
  const cases = [
    ['plain function', 'int f(int a) {\n  return a;\n}\n', [['f', 3]]],
    ['namespace, qualified name, const', 'namespace a::b {\nnamespace {\nint X::g() const {\n\n}\n}\n}\n', [['X::g', 3]]],
    ['braces in comments and strings', 'void h() {\n  // {\n  const char* s = "}{";\n  /* } */ char c = \'{\';\n}\n', [['h', 5]]],
    ['raw string', 'void r() {\n  auto s = R"x(}})x";\n}\n', [['r', 3]]],
    ['class with inline methods, enum, initializers', 'struct S {\n  enum E { A, B };\n  int v{0};\n  int get() const noexcept {\n    return v;\n  }\n};\n', [['get', 3]]],
    ['constructor init list with braces', 'Foo::Foo(int a) : x_{a}, y_(a) {\n  z();\n}\n', [['Foo::Foo', 3]]],
    ['template, trailing return', 'template <class T, class U>\nauto add(T a, U b) -> decltype(a + b) {\n  return a + b;\n}\n', [['add', 3]]],
    ['lambda and local class belong to the function', 'void outer() {\n  auto l = [] {\n  };\n  struct L { void m() {} };\n}\n', [['outer', 5]]],
    ['namespace-scope initializer and lambda: not functions', 'const int t[] = {\n1, 2};\nauto f = [](int x) {\n  return x;\n};\n', []],
    ['lambda argument of a registration call: skipped', 'static bool reg = add("x", [](int) {\n  return 0;\n});\nint after() {\n}\n', [['after', 2]]],
    ['default arguments', 'inline int d(int a = 1, bool b = x == 2) {\n  return a;\n}\n', [['d', 3]]],
    ['function returning a struct', 'struct P mk(int a) {\n}\n', [['mk', 2]]],
    ['operator', 'bool operator==(const A& a, const A& b) {\n  return true;\n}\n', [['operator==', 3]]],
    ['preprocessor lines', '#define X {\nvoid p() {\n#if 1\n#endif\n}\n', [['p', 4]]],
    ['digit separator', 'int q() {\n  return 1\'000;\n}\n', [['q', 3]]],
  ];
  let failed = 0;
  for (const [name, src, want] of cases) {
    const got = scanFunctions(src).map((f) => [f.name, f.lines]);
    const ok = JSON.stringify(got) === JSON.stringify(want);
    if (!ok) ++failed;
    console.log(`${ok ? 'ok  ' : 'FAIL'} ${name}${ok ? '' : `: got ${JSON.stringify(got)}, want ${JSON.stringify(want)}`}`);
  }
  const inc = scanIncludes('#include "a/b.h"\n  # include <vector>\n/* #include "no.h" */\n/*\n#include "no2.h"\n*/\n');
  const incOk = JSON.stringify(inc.map((x) => x.path)) === JSON.stringify(['a/b.h', 'vector']);
  if (!incOk) ++failed;
  console.log(`${incOk ? 'ok  ' : 'FAIL'} includes: ${JSON.stringify(inc.map((x) => x.path))}`);
  const libs = [['engine/core/mesh.h', 'engine/core'], ['engine/pipeline.cpp', 'engine'], ['stages/pack/pack.h', 'stages/pack'],
                ['storage/tile_store.h', 'storage'], ['tools/cracks/cracks.h', 'tools/cracks']];
  for (const [f, l] of libs)
    if (libraryOf(f) !== l) {
      ++failed;
      console.log(`FAIL libraryOf(${f}) = ${libraryOf(f)}, want ${l}`);
    }
  // A small tree: every rule broken once, and a cycle engine/core <-> storage.
  const tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'citylod-structure-'));
  const put = (rel, text) => {
    fs.mkdirSync(path.dirname(path.join(tmp, rel)), {recursive: true});
    fs.writeFileSync(path.join(tmp, rel), text);
  };
  put('engine/core/a.h', '#include "storage/s.h"\n#include <vector>\n');
  put('storage/s.h', '#include "engine/core/a.h"\n#include "engine/e.h"\n');
  put('engine/e.h', '#include "tools/t/t.h"\n');
  put('stages/x/x.cpp', '#include "storage/s.h"\n#include "x.h"\nvoid f() {\n\n\n}\n');
  put('stages/x/x.h', '');
  put('tools/t/t.h', '');
  put('stages/x/k.cu', 'void g() {\n\n\n}\n');
  const r = check(tmp, 3);
  fs.rmSync(tmp, {recursive: true, force: true});
  const keys = r.violations.map((v) => `${v.rules.join(',')} ${v.key}`).sort();
  const want = [
    'core-only-core include engine/core/a.h -> storage/s.h',
    'engine-core-only include storage/s.h -> engine/e.h',
    'function-length function stages/x/x.cpp f',
    'no-cycle cycle engine/core storage',
    'no-engine-tools include engine/e.h -> tools/t/t.h',
    'no-stage-storage include stages/x/x.cpp -> storage/s.h',
  ];
  const treeOk = JSON.stringify(keys) === JSON.stringify(want);
  if (!treeOk) ++failed;
  console.log(`${treeOk ? 'ok  ' : 'FAIL'} fixture tree${treeOk ? '' : `: got ${JSON.stringify(keys, null, 1)}`}`);
  console.log(failed ? `${failed} self-test case(s) failed` : 'self-test: all cases pass');
  return failed ? 1 : 0;
}

// ---------------------------------------------------------------------------------------------

function main(argv) {
  if (argv.includes('--self-test')) return selfTest();
  const arg = (name, dflt) => {
    const i = argv.indexOf(name);
    return i >= 0 ? argv[i + 1] : dflt;
  };
  const root = path.resolve(arg('--root', path.join(path.dirname(new URL(import.meta.url).pathname), '..', '..')));
  const allowFile = arg('--allow', path.join(path.dirname(new URL(import.meta.url).pathname), 'allowlist.txt'));
  const maxLines = Number(arg('--max-lines', '200'));
  const r = check(root, maxLines);
  const list = arg('--functions', null);
  if (list !== null) {
    // every measured function under a path prefix, in file order: the split's layout at a glance
    for (const f of r.functions.filter((x) => x.file.startsWith(list)))
      console.log(`${String(f.lines).padStart(5)}  ${f.file}:${f.start} ${f.name}`);
    return 0;
  }
  const allow = readAllowList(allowFile);
  console.log(`structure: ${r.files} files, ${r.libraries} libraries, ${r.functions.length} functions measured`);
  console.log('library graph:');
  for (const a of [...r.edges.keys()].sort())
    console.log(`  ${a} -> ${[...r.edges.get(a).keys()].sort().join(', ')}`);
  const longest = [...r.functions].sort((a, b) => b.lines - a.lines).slice(0, 12);
  console.log(`longest functions (limit ${maxLines} lines):`);
  for (const f of longest) console.log(`  ${String(f.lines).padStart(5)}  ${f.file}:${f.start} ${f.name}`);
  let fresh = 0;
  console.log(`violations: ${r.violations.length}`);
  for (const v of r.violations.sort((a, b) => (a.key < b.key ? -1 : 1))) {
    const a = allow.entries.get(v.key);
    if (!a) ++fresh;
    console.log(`  ${a ? 'known' : 'NEW  '} [${v.rules.join(', ')}] ${v.key}${a ? `  | ${a.why}` : ''}`);
    for (const d of v.details) console.log(`          ${d}`);
  }
  const present = new Set(r.violations.map((v) => v.key));
  const stale = [...allow.entries.keys()].filter((k) => !present.has(k));
  for (const k of stale)
    console.log(`  GONE  ${k}  (${allowFile}:${allow.entries.get(k).line}: fixed? remove the line)`);
  for (const e of allow.errors) console.log(`  ${e}`);
  if (fresh || stale.length || allow.errors.length) {
    console.log(`FAILED: ${fresh} new violation(s), ${stale.length} allow-list line(s) no longer needed, ` +
                `${allow.errors.length} allow-list error(s)`);
    return 1;
  }
  console.log(`ok: every violation is allow-listed (${allow.entries.size} known)`);
  return 0;
}

if (process.argv[1] && import.meta.url === pathToFileURL(path.resolve(process.argv[1])).href)
  process.exitCode = main(process.argv.slice(2));
