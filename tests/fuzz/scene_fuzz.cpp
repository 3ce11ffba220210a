// libFuzzer target: scene files, JSON text through parsing and validation (engine/scene/scene_json.*).
//
// A scene file is the one input every user writes by hand, so any bytes must end in a SceneError or a
// scene; anything else (a crash, another exception, a hang, a leak) is a finding. A scene that loads must
// also survive what a run does with it before the first step: the memory estimate, and the round trip
// through the resolved DIR/scene.json that --resume reads back.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "engine/scene/scene_def.h"
#include "engine/scene/scene_json.h"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  // Mesh shapes name OBJ files relative to the current directory (parseScene has no scene file):
  // scenes/ makes the shipped "meshes/table.obj" resolve, as it does for scenes/ice_stack.json.
  std::filesystem::current_path(MELTBURN_SCENES_DIR);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  mb::SceneDef scene;
  try {
    scene = mb::parseScene(text);
  } catch (const mb::SceneError&) {
    return 0;  // refused, with the field named: what bad input must get
  }
  (void)mb::estimateMemory(scene);
  const std::string resolved = mb::sceneToJson(scene);
  try {
    (void)mb::parseScene(resolved);
  } catch (const mb::SceneError& e) {
    // A resolved scene that does not load again would make every --resume of this bake fail.
    std::fprintf(stderr, "the resolved scene does not load: %s\n%s\n", e.what(), resolved.c_str());
    std::abort();
  }
  return 0;
}
