#pragma once
/// \file
/// The scene file format (JSON): see README.md, "Scene files". Unknown keys and wrong types are
/// errors naming the JSON path; absent keys take the defaults of scene_def.h.
#include <filesystem>
#include <string>

#include "engine/scene/scene_def.h"

namespace mb {

/// Parses and validates a scene; throws SceneError (path "" for a malformed file).
/// Mesh shapes (`"type": "mesh"`) name OBJ files: relative to the current directory here, and relative
/// to the scene file's directory when loaded with loadScene.
SceneDef parseScene(const std::string& jsonText);
SceneDef loadScene(const std::filesystem::path& file);
/// The resolved scene, every default filled in, as pretty JSON (what DIR/scene.json holds).
std::string sceneToJson(const SceneDef& scene);

}  // namespace mb
