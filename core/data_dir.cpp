#include "core/data_dir.hpp"

#include <dlfcn.h>

#include <cstdlib>
#include <filesystem>
#include <utility>

#include "core/error.hpp"

namespace digiteyes {

namespace fs = std::filesystem;

namespace {

bool holdsData(const fs::path& dir) {
  std::error_code ec;
  return fs::exists(dir / "models" / "full-hand.yaml", ec);
}

// True when `p` lies inside `dir` (both with symlinks resolved).
bool inside(const fs::path& p, const fs::path& dir) {
  std::error_code ec1, ec2;
  const fs::path a = fs::weakly_canonical(p, ec1), d = fs::weakly_canonical(dir, ec2);
  if (ec1 || ec2) return false;
  auto ai = a.begin();
  for (auto di = d.begin(); di != d.end(); ++di, ++ai) {
    if (di->empty()) continue;  // a trailing separator
    if (ai == a.end() || *ai != *di) return false;
  }
  return true;
}

// The shared object holding this code when it is not the executable (the
// Python module), else "".
fs::path selfModule() {
  Dl_info info{};
  if (dladdr(reinterpret_cast<void*>(&holdsData), &info) == 0 || !info.dli_fname ||
      info.dli_fname[0] != '/')
    return {};
  const fs::path f(info.dli_fname);
  return f.extension() == ".so" ? f : fs::path();
}

}  // namespace

std::string dataDir() {
  if (const char* env = std::getenv("DIGITEYES_DATA"); env && *env) return env;
  const fs::path module = selfModule();
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  for (const auto& f : {module, exe})
    if (!f.empty() && inside(f, DIGITEYES_BUILD_DIR) && holdsData(DIGITEYES_SOURCE_DATA_DIR))
      return DIGITEYES_SOURCE_DATA_DIR;
  // PREFIX/lib/python3/dist-packages/MODULE.so, PREFIX/bin/PROGRAM (the install's layout).
  const std::pair<fs::path, const char*> installed[] = {{module, DIGITEYES_MODULE_TO_DATA},
                                                        {exe, DIGITEYES_PROGRAM_TO_DATA}};
  for (const auto& [f, rel] : installed) {
    if (f.empty()) continue;
    const fs::path d = (f.parent_path() / rel).lexically_normal();
    if (holdsData(d)) return d.string();
  }
  if (holdsData(DIGITEYES_INSTALL_DATA_DIR)) return DIGITEYES_INSTALL_DATA_DIR;
  throw InputError(
      std::string(
          "the digiteyes data folder (models/full-hand.yaml, the detector's networks) was not "
          "found: not in share/digiteyes beside the program, nor in ") +
      DIGITEYES_INSTALL_DATA_DIR + "; set DIGITEYES_DATA to the folder that holds models/");
}

std::string dataPath(const std::string& relative) {
  return (fs::path(dataDir()) / relative).string();
}

std::string defaultModelPath() { return dataPath("models/full-hand.yaml"); }

}  // namespace digiteyes
