// Finds the text a JSON pointer (RFC 6901) names in a JSON document, so an error from the
// server's problem+json can be shown at the offending value of the text the user edited.

// Parses `text` and returns a Map from every value's pointer to [start, end) offsets of
// that value in `text` (for object members, the member's value). Throws SyntaxError with
// an `offset` on malformed JSON.
export function pointerSpans(text) {
  const spans = new Map();
  let i = 0;
  const fail = (msg) => {
    const e = new SyntaxError(`${msg} at offset ${i}`);
    e.offset = i;
    throw e;
  };
  const ws = () => {
    while (i < text.length && ' \t\n\r'.includes(text[i])) ++i;
  };
  const string = () => {
    if (text[i] !== '"') fail('expected a string');
    const start = i++;
    while (i < text.length && text[i] !== '"') i += text[i] === '\\' ? 2 : 1;
    if (i >= text.length) fail('unterminated string');
    ++i;
    return JSON.parse(text.slice(start, i));
  };
  const escape = (k) => k.replace(/~/g, '~0').replace(/\//g, '~1');
  const value = (ptr) => {
    ws();
    const start = i;
    const c = text[i];
    if (c === '{') {
      ++i;
      ws();
      if (text[i] === '}') ++i;
      else {
        for (;;) {
          ws();
          const k = string();
          ws();
          if (text[i] !== ':') fail('expected ":"');
          ++i;
          value(`${ptr}/${escape(k)}`);
          ws();
          if (text[i] === ',') { ++i; continue; }
          if (text[i] === '}') { ++i; break; }
          fail('expected "," or "}"');
        }
      }
    } else if (c === '[') {
      ++i;
      ws();
      if (text[i] === ']') ++i;
      else {
        for (let n = 0; ; ++n) {
          value(`${ptr}/${n}`);
          ws();
          if (text[i] === ',') { ++i; continue; }
          if (text[i] === ']') { ++i; break; }
          fail('expected "," or "]"');
        }
      }
    } else if (c === '"') {
      string();
    } else {
      const m = /^(-?\d+(\.\d+)?([eE][+-]?\d+)?|true|false|null)/.exec(text.slice(i, i + 400));
      if (!m) fail('unexpected character');
      i += m[0].length;
    }
    spans.set(ptr, [start, i]);
  };
  value('');
  ws();
  if (i !== text.length) fail('unexpected text after the document');
  return spans;
}

// The span of `pointer` in `text`, or of its nearest ancestor that the text holds (a
// species request names members merged from the preset, which the text may lack).
// Returns {start, end, found: the pointer whose span it is} or null.
export function locatePointer(text, pointer) {
  let spans;
  try {
    spans = pointerSpans(text);
  } catch {
    return null;
  }
  let p = pointer;
  for (;;) {
    const s = spans.get(p);
    if (s) return { start: s[0], end: s[1], found: p };
    if (p === '') return null;
    p = p.slice(0, p.lastIndexOf('/'));
  }
}

// 1-based line and column of an offset.
export function lineColumn(text, offset) {
  const before = text.slice(0, offset).split('\n');
  return { line: before.length, column: before[before.length - 1].length + 1 };
}
