// capture/line_sinks: where `--out` sends the JSON lines: a file (core's
// JsonLinesWriter) or, for `udp://HOST:PORT`, one datagram per line
// (UdpLineSink). Network I/O lives here, beside the other system I/O
// (cameras, files through the capture thread), not in core: the sessions
// (core/session) see only core's LineSink interface.
//
// UDP: each datagram is one complete JSON line with its newline, the same
// bytes as the line in a file. A line longer than kMaxDatagram (65507 bytes,
// the largest IPv4 UDP payload; our lines are a few KB) is never split or
// cut: it is dropped and counted, so a receiver can rely on every datagram
// parsing as one whole line and on the frame numbers telling it what it
// missed. The socket is non-blocking: a receiver that is not there (ICMP port
// unreachable: ECONNREFUSED on the connected socket) or a full socket buffer
// (EAGAIN, ENOBUFS) never stops or slows the tracker; the line is dropped and
// counted by reason, and the summary says how many (report()).
//
// Thread-bound, like every LineSink: the tracker thread writes; the owner closes.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/record.hpp"

namespace digiteyes {

struct UdpTarget {
  std::string host;  // as given (brackets of an IPv6 literal removed)
  int port = 0;
};

bool isUdpUri(const std::string& spec);
// "udp://HOST:PORT" (HOST a name, an IPv4 address or [IPv6]); InputError
// "OPTION URI: ..." naming what is wrong (no host, no port, port 0 or > 65535).
UdpTarget parseUdpUri(const std::string& uri, const std::string& option = "--out");

class UdpLineSink : public LineSink {
 public:
  static constexpr std::size_t kMaxDatagram = 65507;
  // Resolves the host and connects a non-blocking datagram socket;
  // InputError on a bad URI or an unknown host.
  explicit UdpLineSink(const std::string& uri, const std::string& option = "--out");
  ~UdpLineSink() override;
  UdpLineSink(const UdpLineSink&) = delete;
  UdpLineSink& operator=(const UdpLineSink&) = delete;

  void writeRaw(const std::string& json_line) override;  // never throws, never blocks
  void close() override;
  const std::string& name() const override { return uri_; }
  std::string report() const override;

  int64_t lines() const { return lines_; }
  int64_t sent() const { return sent_; }
  int64_t tooBig() const { return too_big_; }
  int64_t refused() const { return refused_; }
  int64_t bufferFull() const { return buffer_full_; }
  int64_t otherErrors() const { return other_; }

 private:
  std::string uri_;
  int fd_ = -1;
  int64_t lines_ = 0, sent_ = 0, too_big_ = 0, refused_ = 0, buffer_full_ = 0, other_ = 0;
  int last_errno_ = 0;  // of an `other` failure, for the report
};

// `--out SPEC`: a UdpLineSink for udp://, else a JsonLinesWriter on the path.
std::unique_ptr<LineSink> openLineSink(const std::string& spec,
                                       const std::string& option = "--out");
// Before any work: each udp:// spec parses and its host resolves, no spec is
// given twice (InputError otherwise); paths are left to their writers.
void checkLineSinkSpecs(const std::vector<std::string>& specs, const std::string& option = "--out");

}  // namespace digiteyes
