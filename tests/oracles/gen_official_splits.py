"""Writes dataloader/src/nuscenes/official_splits.rs from the installed nuscenes-devkit's
nuscenes/utils/splits.py (run with target/oracle-venv/bin/python; prints to stdout)."""
import nuscenes.utils.splits as s, importlib.metadata as md
ver = md.version('nuscenes-devkit')
names = ['train', 'val', 'test', 'mini_train', 'mini_val', 'train_detect', 'train_track']
out = []
out.append('//! The official nuScenes scene-name splits, as hard-coded in nuscenes-devkit %s' % ver)
out.append('//! (`nuscenes/utils/splits.py`: `train`, `val`, `test`, `mini_train`, `mini_val`,')
out.append('//! `train_detect`, `train_track`; `train` is `sorted(set(train_detect + train_track))`).')
out.append('//! Generated from the installed devkit; do not edit by hand. Regenerate with')
out.append('//! `target/oracle-venv/bin/python tests/oracles/gen_official_splits.py > dataloader/src/nuscenes/official_splits.rs`.')
out.append('')
for n in names:
    lst = getattr(s, n)
    out.append('/// `%s` (%d scenes).' % (n, len(lst)))
    out.append('pub const %s: &[&str] = &[' % n.upper())
    line = '   '
    for x in lst:
        item = ' "%s",' % x
        if len(line) + len(item) > 100:
            out.append(line)
            line = '   '
        line += item
    if line.strip():
        out.append(line)
    out.append('];')
    out.append('')
out.append('/// Every official split by its devkit name.')
out.append('pub const ALL: [(&str, &[&str]); 7] = [')
for n in names:
    out.append('    ("%s", %s),' % (n, n.upper()))
out.append('];')
print('\n'.join(out))
