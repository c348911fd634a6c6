// Unit test of client/web/src/pointer.js (how the viewer finds the text a problem's JSON
// pointer names) with node's test runner: node --test tests/web/pointer_test.mjs
import assert from 'node:assert/strict';
import test from 'node:test';
import { lineColumn, locatePointer, pointerSpans } from '../../client/web/src/pointer.js';

const text = `{
  "skeleton": {"internodes": [
    {"id": 0, "parent": null, "start": [0, 0, 0], "end": [0, 0, 1], "base_radius": -0.1},
    {"id": 1, "parent": 0, "start": [0, 0, 0.5], "end": [1, 0, 0.5], "base_radius": 2e-1}
  ]},
  "a/b": {"m~n": "x\\"y"},
  "mesh": {"voxel_size": 0.02},
  "empty": {}, "none": []
}`;
const at = (p) => {
  const s = pointerSpans(text).get(p);
  return s && text.slice(s[0], s[1]);
};

test('every value has its span', () => {
  assert.equal(at('/skeleton/internodes/0/base_radius'), '-0.1');
  assert.equal(at('/skeleton/internodes/1/base_radius'), '2e-1');
  assert.equal(at('/skeleton/internodes/1/start/2'), '0.5');
  assert.equal(at('/skeleton/internodes/0/parent'), 'null');
  assert.equal(at('/mesh'), '{"voxel_size": 0.02}');
  assert.equal(at('/empty'), '{}');
  assert.equal(at('/none'), '[]');
  assert.equal(at(''), text);
});

test('RFC 6901 escapes: ~1 is /, ~0 is ~', () => {
  assert.equal(at('/a~1b/m~0n'), '"x\\"y"');
  assert.equal(at('/a/b'), undefined);
});

test('a pointer the text lacks falls back to its nearest ancestor', () => {
  const loc = locatePointer(text, '/mesh/draco/position_bits');
  assert.equal(loc.found, '/mesh');
  assert.equal(text.slice(loc.start, loc.end), '{"voxel_size": 0.02}');
  assert.equal(locatePointer(text, '/skeleton/internodes/7/end').found, '/skeleton/internodes');
  assert.equal(locatePointer('{"a": ', '/a'), null);  // not JSON: nothing to show
});

test('line and column are 1-based', () => {
  const loc = locatePointer(text, '/skeleton/internodes/0/base_radius');
  const third = text.split('\n')[2];
  assert.deepEqual(lineColumn(text, loc.start), { line: 3, column: third.indexOf('-0.1') + 1 });
  assert.deepEqual(lineColumn(text, 0), { line: 1, column: 1 });
});

test('malformed JSON throws with an offset', () => {
  assert.throws(() => pointerSpans('{"a": 1,}'), (e) => e instanceof SyntaxError && e.offset === 8);
  assert.throws(() => pointerSpans('{"a": 1} x'), SyntaxError);
  assert.throws(() => pointerSpans('{"a": tru}'), SyntaxError);
});
