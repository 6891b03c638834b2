// --out's line sinks: files and UDP datagrams; see line_sinks.hpp.
#include "capture/line_sinks.hpp"

#include <fcntl.h>
#include <netdb.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

#include "core/error.hpp"

namespace digiteyes {
namespace {

constexpr const char* kScheme = "udp://";

struct AddrInfo {
  addrinfo* p = nullptr;
  ~AddrInfo() {
    if (p) freeaddrinfo(p);
  }
};

// Resolves `t` (datagram, numeric port); InputError naming the host.
void resolve(const UdpTarget& t, const std::string& uri, const std::string& option, AddrInfo& out) {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_DGRAM;
  hints.ai_flags = AI_NUMERICSERV;
  const std::string port = std::to_string(t.port);
  const int rc = getaddrinfo(t.host.c_str(), port.c_str(), &hints, &out.p);
  if (rc != 0 || !out.p)
    throw InputError(option + " " + uri + ": unknown host '" + t.host + "' (" + gai_strerror(rc) +
                     ")");
}

}  // namespace

bool isUdpUri(const std::string& spec) { return spec.rfind(kScheme, 0) == 0; }

UdpTarget parseUdpUri(const std::string& uri, const std::string& option) {
  const std::string who = option + " " + uri + ": ";
  if (!isUdpUri(uri)) throw InputError(who + "expected udp://HOST:PORT");
  const std::string rest = uri.substr(std::strlen(kScheme));
  UdpTarget t;
  std::string port;
  if (!rest.empty() && rest[0] == '[') {
    const auto close = rest.find(']');
    if (close == std::string::npos) throw InputError(who + "an IPv6 address needs its closing ']'");
    t.host = rest.substr(1, close - 1);
    if (close + 1 >= rest.size() || rest[close + 1] != ':')
      throw InputError(who + "missing port: expected udp://[ADDRESS]:PORT");
    port = rest.substr(close + 2);
  } else {
    const auto colon = rest.rfind(':');
    if (colon == std::string::npos)
      throw InputError(who + "missing port: expected udp://HOST:PORT");
    t.host = rest.substr(0, colon);
    port = rest.substr(colon + 1);
    if (t.host.find(':') != std::string::npos)
      throw InputError(who + "an IPv6 address goes in brackets: udp://[ADDRESS]:PORT");
  }
  if (t.host.empty()) throw InputError(who + "missing host: expected udp://HOST:PORT");
  if (t.host.find('/') != std::string::npos)
    throw InputError(who + "expected udp://HOST:PORT without a path");
  if (port.empty()) throw InputError(who + "missing port: expected udp://HOST:PORT");
  if (port.size() > 5 || port.find_first_not_of("0123456789") != std::string::npos)
    throw InputError(who + "the port must be a number in 1..65535, got '" + port + "'");
  t.port = std::stoi(port);
  if (t.port < 1 || t.port > 65535)
    throw InputError(who + "the port must be in 1..65535, got " + port);
  return t;
}

UdpLineSink::UdpLineSink(const std::string& uri, const std::string& option) : uri_(uri) {
  const UdpTarget t = parseUdpUri(uri, option);
  AddrInfo ai;
  resolve(t, uri, option, ai);
  int err = 0;
  for (addrinfo* a = ai.p; a; a = a->ai_next) {
    const int fd =
        ::socket(a->ai_family, a->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, a->ai_protocol);
    if (fd < 0) {
      err = errno;
      continue;
    }
    // Connected: send() needs no address, and an ICMP "port unreachable"
    // comes back as ECONNREFUSED on a later send (counted, never fatal).
    if (::connect(fd, a->ai_addr, a->ai_addrlen) == 0) {
      fd_ = fd;
      break;
    }
    err = errno;
    ::close(fd);
  }
  if (fd_ < 0)
    throw InputError(option + " " + uri +
                     ": cannot open a UDP socket to it: " + std::strerror(err));
}

UdpLineSink::~UdpLineSink() {
  if (fd_ >= 0) ::close(fd_);
}

void UdpLineSink::writeRaw(const std::string& json_line) {
  ++lines_;
  if (fd_ < 0) {
    ++other_;
    return;
  }
  const std::string datagram = json_line + "\n";  // the same bytes as the file's line
  if (datagram.size() > kMaxDatagram) {
    ++too_big_;  // never split or cut: a receiver gets whole lines only
    return;
  }
  const ssize_t n = ::send(fd_, datagram.data(), datagram.size(), MSG_DONTWAIT | MSG_NOSIGNAL);
  if (n == static_cast<ssize_t>(datagram.size())) {
    ++sent_;
    return;
  }
  const int e = n < 0 ? errno : EMSGSIZE;
  if (e == ECONNREFUSED)
    ++refused_;
  else if (e == EAGAIN || e == EWOULDBLOCK || e == ENOBUFS)
    ++buffer_full_;
  else if (e == EMSGSIZE)
    ++too_big_;
  else {
    ++other_;
    last_errno_ = e;
  }
}

void UdpLineSink::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

std::string UdpLineSink::report() const {
  char buf[400];
  std::snprintf(
      buf, sizeof buf,
      "%s: %lld of %lld lines sent as datagrams (UDP confirms no delivery); dropped: %lld too big "
      "(> %zu bytes), %lld refused (no receiver), %lld socket buffer full, %lld other",
      uri_.c_str(), static_cast<long long>(sent_), static_cast<long long>(lines_),
      static_cast<long long>(too_big_), kMaxDatagram, static_cast<long long>(refused_),
      static_cast<long long>(buffer_full_), static_cast<long long>(other_));
  std::string s = buf;
  if (last_errno_) s += std::string(" (last: ") + std::strerror(last_errno_) + ")";
  return s;
}

std::unique_ptr<LineSink> openLineSink(const std::string& spec, const std::string& option) {
  if (isUdpUri(spec)) return std::make_unique<UdpLineSink>(spec, option);
  return std::make_unique<JsonLinesWriter>(spec);
}

void checkLineSinkSpecs(const std::vector<std::string>& specs, const std::string& option) {
  for (size_t i = 0; i < specs.size(); ++i) {
    for (size_t j = 0; j < i; ++j)
      if (specs[j] == specs[i]) throw InputError(option + " " + specs[i] + ": given twice");
    if (!isUdpUri(specs[i])) continue;
    AddrInfo ai;
    resolve(parseUdpUri(specs[i], option), specs[i], option, ai);
  }
}

}  // namespace digiteyes
