#!/usr/bin/env bash
# Rewrites the checkpoint fuzzer's seeds (tests/fuzz/corpus_checkpoint): the
# payloads (without header and checksum) of checkpoints psys run writes for three
# presets. Run it after a change of the checkpoint format:
#   tests/fuzz/make_checkpoint_seeds.sh build/release/tools/psys
set -euo pipefail
psys=${1:?usage: make_checkpoint_seeds.sh PATH/TO/psys}
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for p in chain octagon bodies; do
  "$psys" run "$p" --steps 20 --checkpoint-every 10 --out "$work/$p" -q
  # header: 8-byte signature, version, marker, payload size; trailer: 4-byte CRC
  python3 -c 'import sys; b = open(sys.argv[1], "rb").read(); open(sys.argv[2], "wb").write(b[24:-4])' \
    "$work/$p/checkpoint.bin" "$here/corpus_checkpoint/$p.payload"
done
