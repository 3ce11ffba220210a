// libFuzzer target: HDF5 checkpoints (engine/io/checkpoint.*, state_archive.*), the file --resume reads.
//
// A checkpoint is our own file, but by the time it is read it has been on a farm's disks and network:
// truncated by a full disk, flipped bits, a stray file of the same name. Any bytes must end in an
// IoError (--resume then falls back to the checkpoint before) or a state whose hash matches the one
// stored; anything else is a finding. The corpus is real checkpoints of the small scenes in
// tests/fuzz/checkpoint_scenes/ (`meltburn run SCENE --out DIR --threads 1`, frame 2; one cut to half),
// rewritten whenever the checkpoint format changes (format 2: HDF5's checksummed 1.8 metadata).
#include <cstdint>

#include "engine/io/checkpoint.h"
#include "tests/fuzz/fuzz_file.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static mb::fuzz::InputFile file(".h5");
  // Read into an archive that persists across inputs, as a resumed run reads into the state it holds:
  // the reuse of buffers by name and kind and the pruning of stale entries are exercised too (a fresh
  // archive is the same code with nothing to reuse).
  static mb::StateArchive state;
  try {
    mb::readCheckpoint(file.write(data, size), state);
  } catch (const mb::IoError&) {
    state = {};  // after an IoError the archive is partial and must not be used (checkpoint.h)
  }
  return 0;
}
