#include "core/output_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"

namespace digiteyes {
namespace fs = std::filesystem;

namespace {

std::string why(int err) { return std::strerror(err); }

// The path a write lands on: symbolic links followed (also a dangling one).
fs::path resolveLinks(const fs::path& p, const std::string& shown) {
  fs::path cur = p;
  for (int hops = 0; hops < 40; ++hops) {
    std::error_code ec;
    if (!fs::is_symlink(fs::symlink_status(cur, ec))) return cur;
    fs::path next = fs::read_symlink(cur, ec);
    if (ec) throw InputError(shown + ": cannot read the symbolic link: " + ec.message());
    cur = next.is_absolute() ? next : cur.parent_path() / next;
  }
  throw InputError(shown + ": too many levels of symbolic links");
}

// Hidden, in `dir`, with the target's extension (".yaml", ".png", also ".yaml.gz"):
// writers that choose the format by the extension choose the same one.
std::string temporaryName(const fs::path& dir, const fs::path& target) {
  static std::atomic<int> counter{0};
  fs::path stem = target.stem();
  std::string ext = target.extension().string();
  if (ext == ".gz" && !stem.extension().empty()) ext = stem.extension().string() + ext, stem = stem.stem();
  return (dir / ("." + stem.string() + ".part-" + std::to_string(::getpid()) + "-" +
                 std::to_string(counter++) + ext))
      .string();
}

}  // namespace

void writeInPlace(const std::string& path, const std::string& bytes, const std::string& shown) {
  // O_NONBLOCK: a FIFO nobody reads fails (ENXIO) instead of waiting forever.
  const int fd = ::open(path.c_str(), O_WRONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    throw InputError(shown + ": cannot open for writing: " +
                     (err == ENXIO ? std::string("nothing is reading it") : why(err)));
  }
  const int flags = ::fcntl(fd, F_GETFL);
  if (flags >= 0) ::fcntl(fd, F_SETFL, flags & ~O_NONBLOCK);
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int err = n < 0 ? errno : EIO;
      ::close(fd);
      throw InputError(shown + ": write failed: " + why(err));
    }
    done += static_cast<size_t>(n);
  }
  if (::close(fd) != 0) throw InputError(shown + ": write failed: " + why(errno));
}

OutputFile::OutputFile(const std::string& target) : shown_(target) {
  if (target.empty()) throw InputError("an output file name is empty");
  const fs::path t = resolveLinks(fs::path(target), shown_);
  target_ = t.string();
  std::error_code ec;
  const fs::file_status st = fs::status(t, ec);
  if (fs::is_directory(st)) throw InputError(shown_ + ": is a folder, expected a file name");
  if (fs::exists(st) && !fs::is_regular_file(st)) {
    // A device, FIFO or socket is written in place; the bytes are first
    // produced in a temporary file of the system's temporary folder.
    special_ = true;
    tmp_ = temporaryName(fs::temp_directory_path(ec), t.filename().empty() ? fs::path("out") : t);
    return;
  }
  const fs::path dir = t.parent_path().empty() ? fs::path(".") : t.parent_path();
  if (!fs::is_directory(dir, ec))
    throw InputError(shown_ + ": folder " + dir.string() + " does not exist");
  tmp_ = temporaryName(dir, t);
}

OutputFile::~OutputFile() {
  if (!done_ && !tmp_.empty()) {
    std::error_code ec;
    fs::remove(tmp_, ec);
  }
}

void OutputFile::commit() {
  if (done_) return;
  std::error_code ec;
  if (!fs::is_regular_file(tmp_, ec)) throw InputError(shown_ + ": cannot write (nothing was written)");
  if (special_) {
    std::ifstream in(tmp_, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (!in.good() && !in.eof()) throw InputError(shown_ + ": cannot read back what was written");
    writeInPlace(target_, bytes, shown_);
    fs::remove(tmp_, ec);
  } else {
    fs::rename(tmp_, target_, ec);
    if (ec) throw InputError(shown_ + ": cannot write: " + ec.message());
  }
  done_ = true;
}

void writeOutputFile(const std::string& path, const std::string& bytes) {
  OutputFile out(path);
  {
    std::FILE* f = std::fopen(out.path().c_str(), "wb");
    if (!f) throw InputError(path + ": cannot write: " + why(errno));
    const bool ok = std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size() && std::fflush(f) == 0;
    const int err = errno;
    if (std::fclose(f) != 0 || !ok) throw InputError(path + ": write failed: " + why(ok ? errno : err));
  }
  out.commit();
}

void makeOutputFolder(const std::string& dir, const std::string& option) {
  const std::string who = option.empty() ? dir : option + " " + dir;
  std::error_code ec;
  if (fs::exists(dir, ec) && !fs::is_directory(dir, ec)) throw InputError(who + ": is a file, expected a folder");
  fs::create_directories(dir, ec);
  if (ec || !fs::is_directory(dir)) throw InputError(who + ": cannot create the folder: " + (ec ? ec.message() : "unknown reason"));
  if (::access(dir.c_str(), W_OK | X_OK) != 0) throw InputError(who + ": cannot write into the folder: " + why(errno));
}

void checkImageOutput(const std::string& path) {
  if (!cv::haveImageWriter(path)) {
    const std::string ext = fs::path(path).extension().string();
    throw InputError(path + ": cannot write an image of type '" + (ext.empty() ? std::string("(none)") : ext) +
                     "' (use .png or .jpg)");
  }
  OutputFile probe(path);  // the folder exists, the name is not a folder
}

void writeImageFile(const std::string& path, const cv::Mat& image, const std::vector<int>& params) {
  checkImageOutput(path);
  if (image.empty()) throw InputError(path + ": nothing to write (empty image)");
  OutputFile out(path);
  bool ok = false;
  try {
    ok = cv::imwrite(out.path(), image, params);
  } catch (const cv::Exception& e) {
    throw InputError(path + ": cannot write the image (" + e.err + ")");
  }
  if (!ok) throw InputError(path + ": cannot write the image (disk full or no permission?)");
  out.commit();
}

}  // namespace digiteyes
