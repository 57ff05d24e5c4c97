#pragma once

/// XDF (Extensible Data Format, the file format of Lab Streaming Layer
/// recordings; specification: github.com/sccn/xdf, wiki "Specifications",
/// version 1.0): a crash-safe writer and a streaming, bounded-memory reader.
///
/// File layout: the magic "XDF:" and then chunks, all integers little-endian:
///
///     chunk   = NumLengthBytes (uint8: 1, 4 or 8), Length (that many bytes,
///               unsigned; counts the tag and the content), Tag (uint16), content
///     1 FileHeader   XML
///     2 StreamHeader uint32 stream id, XML
///     3 Samples      uint32 stream id, varlen sample count, samples; a sample is
///                    TimeStampBytes (uint8 0 or 8), [double seconds], values
///                    (numeric: channel_count values of the stream's format;
///                    string: per channel a varlen byte count and the bytes)
///     4 ClockOffset  uint32 stream id, double collection time, double offset
///     5 Boundary     the 16-byte UUID 43A546DC-CBF5-410F-B30E-D5467383CBE4
///     6 StreamFooter uint32 stream id, XML
///
/// "varlen" is the same NumLengthBytes + value encoding as the chunk length.
///
/// Crash safety (writer): samples are buffered per stream and written as one
/// Samples chunk per stream, followed by fflush, whenever the oldest buffered
/// sample is older than `flush_interval` (default 50 ms; checked on every push
/// and by flush_if_due(), which a recorder calls from its receive loop) or a
/// buffer reaches `max_chunk_bytes`. A crash or SIGKILL of the recording
/// process therefore loses only samples younger than the flush interval plus
/// the polling period: what fflush handed to the kernel survives the process.
/// Power loss additionally needs fsync, done every `fsync_interval` (default
/// 1 s). A chunk cut by a crash is incomplete and the reader stops before it.
///
/// Reader: XdfReader::next() decodes one chunk at a time into a reused buffer.
/// Every length field is checked against a cap (`XdfReaderLimits`) and against
/// the bytes left in the file before anything is allocated, so a forged length
/// allocates nothing. A file cut inside a chunk ends the stream of chunks with
/// end() == XdfEnd::truncated and stopped_at() naming the first byte of the
/// incomplete chunk; a file that is not XDF or is corrupt in the middle throws
/// InputError with the byte offset of the problem. XDF has no checksums: a
/// flipped bit inside a sample value cannot be detected by any reader.

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <istream>
#include <limits>
#include <map>
#include <optional>
#include <presentpostures/error.hpp>
#include <presentpostures/io/validate.hpp>
#include <string>
#include <string_view>
#include <system_error>
#include <type_traits>
#include <utility>
#include <vector>

#if defined(__unix__) || defined(__APPLE__)
#include <unistd.h>
#endif

namespace presentpostures::io {

enum class XdfTag : std::uint16_t {
  file_header = 1,
  stream_header = 2,
  samples = 3,
  clock_offset = 4,
  boundary = 5,
  stream_footer = 6,
};

/// The value formats XDF defines (the stream header's `<channel_format>`).
enum class XdfFormat : std::uint8_t { float32, double64, string, int8, int16, int32, int64 };

constexpr std::string_view xdf_format_name(XdfFormat format) {
  switch (format) {
    case XdfFormat::float32: return "float32";
    case XdfFormat::double64: return "double64";
    case XdfFormat::string: return "string";
    case XdfFormat::int8: return "int8";
    case XdfFormat::int16: return "int16";
    case XdfFormat::int32: return "int32";
    case XdfFormat::int64: return "int64";
  }
  return "";
}

inline std::optional<XdfFormat> parse_xdf_format(std::string_view name) {
  for (const XdfFormat f : {XdfFormat::float32, XdfFormat::double64, XdfFormat::string, XdfFormat::int8,
                            XdfFormat::int16, XdfFormat::int32, XdfFormat::int64})
    if (xdf_format_name(f) == name) return f;
  return std::nullopt;
}

/// Bytes per value on disk; 0 for strings (length-prefixed).
constexpr std::size_t xdf_value_bytes(XdfFormat format) {
  switch (format) {
    case XdfFormat::float32: return 4;
    case XdfFormat::double64: return 8;
    case XdfFormat::string: return 0;
    case XdfFormat::int8: return 1;
    case XdfFormat::int16: return 2;
    case XdfFormat::int32: return 4;
    case XdfFormat::int64: return 8;
  }
  return 0;
}

/// The 16 bytes of every Boundary chunk.
inline constexpr std::array<std::uint8_t, 16> xdf_boundary_uuid{
    0x43, 0xA5, 0x46, 0xDC, 0xCB, 0xF5, 0x41, 0x0F, 0xB3, 0x0E, 0xD5, 0x46, 0x73, 0x83, 0xCB, 0xE4};

/// Name/text pairs: the writer emits each as `<name>text</name>`, the reader
/// returns the text-only children of an element this way.
using XmlFields = std::vector<std::pair<std::string, std::string>>;

/// What a StreamHeader says. `desc` holds extra `<desc>` children (after
/// `<channels>`); readers return every text-only child of `<desc>`.
struct XdfStreamInfo {
  std::string name;
  std::string type;
  std::string source_id;
  XdfFormat format = XdfFormat::double64;
  std::uint32_t channel_count = 0;
  double nominal_srate = 0.0;               ///< Hz; 0 means irregular
  std::vector<std::string> channel_labels;  ///< empty, or one per channel
  XmlFields desc;
};

namespace detail {

// ---------------------------------------------------------------- XML ----

inline bool xml_name_char(char c, bool first) {
  const auto u = static_cast<unsigned char>(c);
  if (std::isalpha(u) || c == '_' || c == ':' || u >= 0x80) return true;
  return !first && (std::isdigit(u) || c == '-' || c == '.');
}

inline bool valid_xml_name(std::string_view name) {
  if (name.empty() || !xml_name_char(name.front(), true)) return false;
  for (const char c : name)
    if (!xml_name_char(c, false)) return false;
  return true;
}

/// Text that XML 1.0 can carry: no control characters except tab, LF, CR.
inline bool valid_xml_text(std::string_view text) {
  for (const char c : text) {
    const auto u = static_cast<unsigned char>(c);
    if (u < 0x20 && c != '\t' && c != '\n' && c != '\r') return false;
  }
  return true;
}

inline void append_xml_escaped(std::string& out, std::string_view text) {
  PRESENTPOSTURES_ASSERT(valid_xml_text(text), "XML text must not contain control characters");
  for (const char c : text) {
    switch (c) {
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '&': out += "&amp;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&apos;"; break;
      default: out += c;
    }
  }
}

inline void append_xml_element(std::string& out, std::string_view name, std::string_view text) {
  PRESENTPOSTURES_ASSERT(valid_xml_name(name), "XML element names must be valid XML names");
  out += '<';
  out += name;
  out += '>';
  append_xml_escaped(out, text);
  out += "</";
  out += name;
  out += '>';
}

/// Shortest text that parses back to exactly `value` (locale independent).
inline std::string format_double(double value) {
  std::array<char, 32> buffer{};
  const auto result = std::to_chars(buffer.data(), buffer.data() + buffer.size(), value);
  return std::string(buffer.data(), result.ptr);
}

inline std::optional<double> parse_double_text(std::string_view text) {
  while (!text.empty() && std::isspace(static_cast<unsigned char>(text.front()))) text.remove_prefix(1);
  while (!text.empty() && std::isspace(static_cast<unsigned char>(text.back()))) text.remove_suffix(1);
  if (!text.empty() && text.front() == '+') text.remove_prefix(1);
  double value = 0;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || error != std::errc() || end != text.data() + text.size()) return std::nullopt;
  return value;
}

inline std::optional<std::uint64_t> parse_uint_text(std::string_view text) {
  while (!text.empty() && std::isspace(static_cast<unsigned char>(text.front()))) text.remove_prefix(1);
  while (!text.empty() && std::isspace(static_cast<unsigned char>(text.back()))) text.remove_suffix(1);
  std::uint64_t value = 0;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || error != std::errc() || end != text.data() + text.size()) return std::nullopt;
  return value;
}

struct XmlNode {
  std::string name;
  std::string text;  ///< concatenated character data directly inside this element
  std::vector<XmlNode> children;

  const XmlNode* child(std::string_view child_name) const {
    for (const auto& c : children)
      if (c.name == child_name) return &c;
    return nullptr;
  }
  std::optional<std::string_view> child_text(std::string_view child_name) const {
    const XmlNode* c = child(child_name);
    if (c == nullptr) return std::nullopt;
    return std::string_view(c->text);
  }
};

/// A small, non-validating XML parser for XDF headers and footers: elements,
/// attributes (skipped), character data, the five named entities, numeric
/// character references, CDATA, comments and processing instructions.
/// DOCTYPE is refused (no entity expansion). Iterative with a depth cap, so
/// hostile input cannot exhaust the stack. Errors throw InputError with the
/// absolute byte offset (`base_offset` + position).
class XmlParser {
 public:
  static constexpr std::size_t max_depth = 64;

  XmlParser(std::string_view text, std::string source, std::uint64_t base_offset)
      : text_(text), source_(std::move(source)), base_(base_offset) {}

  XmlNode parse() {
    XmlNode document;
    std::vector<XmlNode*> open{&document};
    bool have_root = false;
    while (pos_ < text_.size()) {
      if (text_[pos_] != '<') {
        const std::size_t start = pos_;
        std::string data;
        while (pos_ < text_.size() && text_[pos_] != '<') {
          if (text_[pos_] == '&') {
            append_reference(data);
          } else {
            data += text_[pos_++];
          }
        }
        if (open.size() == 1) {
          for (const char c : data)
            if (!std::isspace(static_cast<unsigned char>(c))) fail(start, "text outside the root element");
        } else {
          open.back()->text += data;
        }
        continue;
      }
      if (starts_with("<?")) {
        skip_past("?>", "unterminated processing instruction");
      } else if (starts_with("<!--")) {
        skip_past("-->", "unterminated comment");
      } else if (starts_with("<![CDATA[")) {
        if (open.size() == 1) fail(pos_, "CDATA outside the root element");
        const std::size_t start = pos_ + 9;
        const std::size_t end = text_.find("]]>", start);
        if (end == std::string_view::npos) fail(pos_, "unterminated CDATA section");
        open.back()->text.append(text_.substr(start, end - start));
        pos_ = end + 3;
      } else if (starts_with("<!")) {
        fail(pos_, "DOCTYPE and other declarations are not allowed");
      } else if (starts_with("</")) {
        const std::size_t start = pos_;
        pos_ += 2;
        const std::string_view name = read_name();
        skip_space();
        expect('>');
        if (open.size() == 1 || open.back()->name != name)
          fail(start, "closing tag </" + std::string(name) + "> does not match");
        open.pop_back();
      } else {
        const std::size_t start = pos_;
        ++pos_;
        const std::string_view name = read_name();
        if (open.size() == 1) {
          if (have_root) fail(start, "a second root element");
          have_root = true;
        }
        if (open.size() > max_depth) fail(start, "elements nested too deeply");
        open.back()->children.push_back(XmlNode{std::string(name), {}, {}});
        XmlNode* node = &open.back()->children.back();
        bool self_closing = false;
        for (;;) {
          skip_space();
          if (pos_ >= text_.size()) fail(start, "unterminated start tag");
          if (text_[pos_] == '>') {
            ++pos_;
            break;
          }
          if (starts_with("/>")) {
            pos_ += 2;
            self_closing = true;
            break;
          }
          read_name();
          skip_space();
          expect('=');
          skip_space();
          if (pos_ >= text_.size() || (text_[pos_] != '"' && text_[pos_] != '\''))
            fail(pos_, "attribute value must be quoted");
          const char quote = text_[pos_++];
          const std::size_t end = text_.find(quote, pos_);
          if (end == std::string_view::npos) fail(pos_, "unterminated attribute value");
          pos_ = end + 1;
        }
        if (!self_closing) open.push_back(node);
      }
    }
    if (open.size() != 1) fail(pos_, "element <" + open.back()->name + "> is not closed");
    if (!have_root) fail(0, "no root element");
    return std::move(document.children.front());
  }

 private:
  [[noreturn]] void fail(std::size_t at, const std::string& problem) const {
    throw InputError({source_, std::nullopt, std::nullopt, base_ + at}, "XML: " + problem);
  }
  bool starts_with(std::string_view prefix) const { return text_.substr(pos_, prefix.size()) == prefix; }
  void skip_past(std::string_view terminator, const char* problem) {
    const std::size_t end = text_.find(terminator, pos_);
    if (end == std::string_view::npos) fail(pos_, problem);
    pos_ = end + terminator.size();
  }
  void skip_space() {
    while (pos_ < text_.size() && std::isspace(static_cast<unsigned char>(text_[pos_]))) ++pos_;
  }
  void expect(char c) {
    if (pos_ >= text_.size() || text_[pos_] != c) fail(pos_, std::string("expected '") + c + "'");
    ++pos_;
  }
  std::string_view read_name() {
    const std::size_t start = pos_;
    while (pos_ < text_.size() && xml_name_char(text_[pos_], pos_ == start)) ++pos_;
    if (pos_ == start) fail(start, "expected a name");
    return text_.substr(start, pos_ - start);
  }
  void append_reference(std::string& out) {
    const std::size_t start = pos_;
    const std::size_t end = text_.find(';', pos_);
    if (end == std::string_view::npos || end - pos_ > 12) fail(start, "malformed character reference");
    const std::string_view ref = text_.substr(pos_ + 1, end - pos_ - 1);
    pos_ = end + 1;
    if (ref == "lt")
      out += '<';
    else if (ref == "gt")
      out += '>';
    else if (ref == "amp")
      out += '&';
    else if (ref == "quot")
      out += '"';
    else if (ref == "apos")
      out += '\'';
    else if (ref.size() >= 2 && ref[0] == '#') {
      std::uint32_t code = 0;
      const bool hex = ref[1] == 'x';
      const std::string_view digits = ref.substr(hex ? 2 : 1);
      const auto [p, error] =
          std::from_chars(digits.data(), digits.data() + digits.size(), code, hex ? 16 : 10);
      if (digits.empty() || error != std::errc() || p != digits.data() + digits.size() || code == 0 ||
          code > 0x10FFFF || (code >= 0xD800 && code <= 0xDFFF))
        fail(start, "invalid character reference");
      append_utf8(out, code);
    } else {
      fail(start, "unknown entity &" + std::string(ref) + ";");
    }
  }
  static void append_utf8(std::string& out, std::uint32_t code) {
    if (code < 0x80) {
      out += static_cast<char>(code);
    } else if (code < 0x800) {
      out += static_cast<char>(0xC0 | (code >> 6));
      out += static_cast<char>(0x80 | (code & 0x3F));
    } else if (code < 0x10000) {
      out += static_cast<char>(0xE0 | (code >> 12));
      out += static_cast<char>(0x80 | ((code >> 6) & 0x3F));
      out += static_cast<char>(0x80 | (code & 0x3F));
    } else {
      out += static_cast<char>(0xF0 | (code >> 18));
      out += static_cast<char>(0x80 | ((code >> 12) & 0x3F));
      out += static_cast<char>(0x80 | ((code >> 6) & 0x3F));
      out += static_cast<char>(0x80 | (code & 0x3F));
    }
  }

  std::string_view text_;
  std::string source_;
  std::uint64_t base_;
  std::size_t pos_ = 0;
};

inline XmlFields text_children(const XmlNode& node) {
  XmlFields fields;
  for (const auto& c : node.children)
    if (c.children.empty()) fields.emplace_back(c.name, c.text);
  return fields;
}

// -------------------------------------------------------- byte encoding ----

template <typename UInt>
void append_le(std::string& out, UInt value) {
  for (std::size_t i = 0; i < sizeof(UInt); ++i) out += static_cast<char>((value >> (8 * i)) & 0xFF);
}

inline void append_f64(std::string& out, double value) {
  std::uint64_t bits = 0;
  std::memcpy(&bits, &value, sizeof bits);
  append_le(out, bits);
}

inline void append_f32(std::string& out, float value) {
  std::uint32_t bits = 0;
  std::memcpy(&bits, &value, sizeof bits);
  append_le(out, bits);
}

/// XDF variable-length unsigned integer: the smallest of 1, 4, 8 bytes.
inline void append_varlen(std::string& out, std::uint64_t value) {
  if (value <= 0xFF) {
    out += static_cast<char>(1);
    out += static_cast<char>(value);
  } else if (value <= 0xFFFFFFFFu) {
    out += static_cast<char>(4);
    append_le(out, static_cast<std::uint32_t>(value));
  } else {
    out += static_cast<char>(8);
    append_le(out, value);
  }
}

template <typename UInt>
UInt load_le(const unsigned char* p) {
  UInt value = 0;
  for (std::size_t i = 0; i < sizeof(UInt); ++i)
    value = static_cast<UInt>(value | (static_cast<UInt>(p[i]) << (8 * i)));
  return value;
}

/// Bounds-checked little-endian reads from one chunk's content; every failure
/// names the absolute byte offset.
class ByteCursor {
 public:
  ByteCursor(const unsigned char* data, std::size_t size, std::uint64_t base, const std::string& source)
      : data_(data), size_(size), base_(base), source_(source) {}

  std::size_t remaining() const { return size_ - pos_; }
  std::uint64_t offset() const { return base_ + pos_; }

  [[noreturn]] void fail(const std::string& problem) const {
    throw InputError({source_, std::nullopt, std::nullopt, offset()}, problem);
  }
  const unsigned char* take(std::size_t n, const char* what) {
    if (n > remaining()) fail(std::string("chunk ends inside ") + what);
    const unsigned char* p = data_ + pos_;
    pos_ += n;
    return p;
  }
  std::uint8_t u8(const char* what) { return *take(1, what); }
  std::uint32_t u32(const char* what) { return load_le<std::uint32_t>(take(4, what)); }
  std::uint64_t u64(const char* what) { return load_le<std::uint64_t>(take(8, what)); }
  double f64(const char* what) {
    const std::uint64_t bits = u64(what);
    double value = 0;
    std::memcpy(&value, &bits, sizeof value);
    return value;
  }
  std::uint64_t varlen(const char* what) {
    const std::uint64_t at = offset();
    switch (u8(what)) {
      case 1: return u8(what);
      case 4: return u32(what);
      case 8: return u64(what);
      default:
        throw InputError(
            {source_, std::nullopt, std::nullopt, at},
            std::string("invalid variable-length integer (byte count not 1, 4 or 8) in ") + what);
    }
  }

 private:
  const unsigned char* data_;
  std::size_t size_;
  std::uint64_t base_;
  const std::string& source_;
  std::size_t pos_ = 0;
};

inline std::string stream_header_xml(const XdfStreamInfo& info, double created_at) {
  std::string xml = "<?xml version=\"1.0\"?>\n<info>";
  append_xml_element(xml, "name", info.name);
  append_xml_element(xml, "type", info.type);
  append_xml_element(xml, "channel_count", std::to_string(info.channel_count));
  append_xml_element(xml, "nominal_srate", format_double(info.nominal_srate));
  append_xml_element(xml, "channel_format", xdf_format_name(info.format));
  append_xml_element(xml, "source_id", info.source_id);
  append_xml_element(xml, "created_at", format_double(created_at));
  xml += "<desc>";
  if (!info.channel_labels.empty()) {
    xml += "<channels>";
    for (const auto& label : info.channel_labels) {
      xml += "<channel>";
      append_xml_element(xml, "label", label);
      xml += "</channel>";
    }
    xml += "</channels>";
  }
  for (const auto& [name, text] : info.desc) append_xml_element(xml, name, text);
  xml += "</desc></info>\n";
  return xml;
}

}  // namespace detail

// ================================================================ writer ====

struct XdfWriterOptions {
  /// Largest age of a buffered sample before it is written and fflush'ed.
  std::chrono::nanoseconds flush_interval = std::chrono::milliseconds(50);
  /// fsync cadence (durability against power loss). Zero: after every flush;
  /// negative: never (a process crash still loses nothing flushed).
  std::chrono::nanoseconds fsync_interval = std::chrono::seconds(1);
  /// A Boundary chunk is written at a flush once this much time has passed
  /// since the last one (LabRecorder does the same, every 10 s), so that
  /// tools can resynchronise after damage.
  std::chrono::nanoseconds boundary_interval = std::chrono::seconds(10);
  /// A stream's buffer is written as a chunk once it holds this many bytes.
  std::size_t max_chunk_bytes = std::size_t{1} << 20;
  /// False: chunks and Boundary chunks follow the data only (a Samples chunk per stream at
  /// max_chunk_bytes, each followed by a Boundary, the rest at close()), never the wall clock,
  /// so the same samples give the same bytes. For files written offline (the simulator); a
  /// recorder keeps true, or a crash loses everything not yet a full chunk.
  bool wall_clock = true;
};

/// The options for a file written offline, from data rather than as it arrives (the
/// simulator): `wall_clock` false, so the same samples always give the same bytes.
inline XdfWriterOptions offline_xdf_writer_options() {
  XdfWriterOptions options;
  options.wall_clock = false;
  return options;
}

/// Writes one XDF file. Not thread-safe: one writer per recording thread.
/// Failures of the file system throw std::system_error.
class XdfWriter {
 public:
  using Clock = std::chrono::steady_clock;

  /// Creates (or truncates) `path`, writes the magic and the FileHeader
  /// (`<info><version>1.0</version>`, `header_fields`, `</info>`) and flushes.
  explicit XdfWriter(const std::string& path, XdfWriterOptions options = {},
                     const XmlFields& header_fields = {})
      : path_(path), options_(options) {
    file_ = std::fopen(path.c_str(), "wb");
    if (file_ == nullptr) throw std::system_error(errno, std::generic_category(), "cannot create " + path);
    std::string xml = "<?xml version=\"1.0\"?>\n<info><version>1.0</version>";
    for (const auto& [name, text] : header_fields) detail::append_xml_element(xml, name, text);
    xml += "</info>\n";
    std::string bytes = "XDF:";
    append_chunk(bytes, XdfTag::file_header, nullptr, xml);
    write(bytes);
    last_boundary_ = last_fsync_ = Clock::now();
    flush_file(true);
  }

  XdfWriter(const XdfWriter&) = delete;
  XdfWriter& operator=(const XdfWriter&) = delete;

  /// Closes the file if close() was not called; errors are swallowed here,
  /// call close() to see them.
  ~XdfWriter() {
    try {
      close();
    } catch (...) {
      if (file_ != nullptr) std::fclose(file_);
    }
  }

  /// Declares a stream and writes its StreamHeader at once. Stream ids count
  /// from 1 in the order of declaration. Precondition: channel_count > 0 and
  /// channel_labels empty or one per channel.
  std::uint32_t add_stream(const XdfStreamInfo& info, double created_at_s = 0.0) {
    PRESENTPOSTURES_ASSERT(file_ != nullptr, "writer is closed");
    PRESENTPOSTURES_ASSERT(info.channel_count > 0, "a stream needs at least one channel");
    PRESENTPOSTURES_ASSERT(info.channel_labels.empty() || info.channel_labels.size() == info.channel_count,
                           "channel_labels must be empty or one per channel");
    const auto id = static_cast<std::uint32_t>(streams_.size() + 1);
    streams_.push_back(Stream{info, {}, 0, 0.0, 0.0, {}, {}});
    std::string bytes;
    append_chunk(bytes, XdfTag::stream_header, &id, detail::stream_header_xml(info, created_at_s));
    write(bytes);
    flush_file(false);
    return id;
  }

  /// Appends one numeric sample (`count` == channel_count values) with its
  /// time stamp in seconds. Values are stored in the stream's format:
  /// float32 rounds to float (the caller chose float32); integer formats
  /// require integral values within range (precondition, never truncated).
  template <typename T>
  void push_sample(std::uint32_t stream_id, double timestamp_s, const T* values, std::size_t count) {
    static_assert(std::is_arithmetic_v<T>, "numeric values only");
    Stream& s = stream(stream_id);
    PRESENTPOSTURES_ASSERT(s.info.format != XdfFormat::string, "use push_strings for string streams");
    PRESENTPOSTURES_ASSERT(count == s.info.channel_count, "one value per channel");
    begin_sample(s, timestamp_s);
    for (std::size_t i = 0; i < count; ++i) append_value(s.pending, s.info.format, values[i]);
    end_sample(s);
  }

  template <typename T>
  void push_sample(std::uint32_t stream_id, double timestamp_s, const std::vector<T>& values) {
    push_sample(stream_id, timestamp_s, values.data(), values.size());
  }

  /// Appends one sample of a string stream (one string per channel). Strings
  /// are byte sequences (XDF says UTF-8); they are stored unchanged.
  void push_strings(std::uint32_t stream_id, double timestamp_s, const std::string_view* values,
                    std::size_t count) {
    Stream& s = stream(stream_id);
    PRESENTPOSTURES_ASSERT(s.info.format == XdfFormat::string, "push_strings needs a string stream");
    PRESENTPOSTURES_ASSERT(count == s.info.channel_count, "one value per channel");
    begin_sample(s, timestamp_s);
    for (std::size_t i = 0; i < count; ++i) {
      detail::append_varlen(s.pending, values[i].size());
      s.pending.append(values[i]);
    }
    end_sample(s);
  }

  void push_string(std::uint32_t stream_id, double timestamp_s, std::string_view value) {
    push_strings(stream_id, timestamp_s, &value, 1);
  }

  /// Writes a ClockOffset chunk (LSL semantics: add `offset_s` to the
  /// stream's time stamps near `collection_time_s` to map them to the
  /// recorder's clock). Pending samples of the stream are written first so
  /// that the chunk order follows time.
  void push_clock_offset(std::uint32_t stream_id, double collection_time_s, double offset_s) {
    Stream& s = stream(stream_id);
    std::string bytes;
    append_samples_chunk(bytes, stream_id, s);
    std::string content;
    detail::append_f64(content, collection_time_s);
    detail::append_f64(content, offset_s);
    append_chunk(bytes, XdfTag::clock_offset, &stream_id, content);
    s.clock_offsets.emplace_back(collection_time_s, offset_s);
    write(bytes);
  }

  /// Extra text-only elements for a stream's footer (written by close()).
  void set_footer_fields(std::uint32_t stream_id, XmlFields fields) {
    stream(stream_id).footer_fields = std::move(fields);
  }

  /// Writes every buffered sample as chunks and fflushes (fsync per policy).
  void flush() {
    PRESENTPOSTURES_ASSERT(file_ != nullptr, "writer is closed");
    std::string bytes;
    for (std::size_t i = 0; i < streams_.size(); ++i)
      append_samples_chunk(bytes, static_cast<std::uint32_t>(i + 1), streams_[i]);
    const auto now = Clock::now();
    if (options_.wall_clock && now - last_boundary_ >= options_.boundary_interval) {
      append_boundary(bytes);
      last_boundary_ = now;
    }
    write(bytes);
    oldest_pending_.reset();
    flush_file(false);
  }

  /// Flushes when the oldest buffered sample has waited `flush_interval`.
  /// A recorder calls this from its receive loop even when nothing arrives.
  void flush_if_due() {
    if (options_.wall_clock && oldest_pending_ && Clock::now() - *oldest_pending_ >= options_.flush_interval)
      flush();
  }

  /// Flushes, writes a StreamFooter per stream and a final Boundary, fsyncs
  /// and closes. Idempotent.
  void close() {
    if (file_ == nullptr) return;
    flush();
    std::string bytes;
    for (std::size_t i = 0; i < streams_.size(); ++i) {
      const Stream& s = streams_[i];
      std::string xml = "<?xml version=\"1.0\"?>\n<info>";
      if (s.sample_count > 0) {
        detail::append_xml_element(xml, "first_timestamp", detail::format_double(s.first_timestamp));
        detail::append_xml_element(xml, "last_timestamp", detail::format_double(s.last_timestamp));
      }
      detail::append_xml_element(xml, "sample_count", std::to_string(s.sample_count));
      if (s.sample_count > 1 && s.last_timestamp > s.first_timestamp)
        detail::append_xml_element(xml, "measured_srate",
                                   detail::format_double(static_cast<double>(s.sample_count - 1) /
                                                         (s.last_timestamp - s.first_timestamp)));
      xml += "<clock_offsets>";
      for (const auto& [time, value] : s.clock_offsets) {
        xml += "<offset>";
        detail::append_xml_element(xml, "time", detail::format_double(time));
        detail::append_xml_element(xml, "value", detail::format_double(value));
        xml += "</offset>";
      }
      xml += "</clock_offsets>";
      for (const auto& [name, text] : s.footer_fields) detail::append_xml_element(xml, name, text);
      xml += "</info>\n";
      const auto id = static_cast<std::uint32_t>(i + 1);
      append_chunk(bytes, XdfTag::stream_footer, &id, xml);
    }
    append_boundary(bytes);
    write(bytes);
    flush_file(true);
    const int result = std::fclose(file_);
    file_ = nullptr;
    if (result != 0) throw std::system_error(errno, std::generic_category(), "cannot close " + path_);
  }

  std::uint64_t bytes_written() const { return bytes_written_; }
  std::size_t stream_count() const { return streams_.size(); }
  const XdfStreamInfo& stream_info(std::uint32_t stream_id) const {
    PRESENTPOSTURES_ASSERT(stream_id >= 1 && stream_id <= streams_.size(), "unknown stream id");
    return streams_[stream_id - 1].info;
  }
  std::uint64_t sample_count(std::uint32_t stream_id) const {
    PRESENTPOSTURES_ASSERT(stream_id >= 1 && stream_id <= streams_.size(), "unknown stream id");
    return streams_[stream_id - 1].sample_count;
  }

 private:
  struct Stream {
    XdfStreamInfo info;
    std::string pending;  ///< encoded samples not yet written
    std::uint64_t pending_count = 0;
    double first_timestamp = 0.0;
    double last_timestamp = 0.0;
    std::vector<std::pair<double, double>> clock_offsets;
    XmlFields footer_fields;
    std::uint64_t sample_count = 0;
  };

  Stream& stream(std::uint32_t stream_id) {
    PRESENTPOSTURES_ASSERT(file_ != nullptr, "writer is closed");
    PRESENTPOSTURES_ASSERT(stream_id >= 1 && stream_id <= streams_.size(), "unknown stream id");
    return streams_[stream_id - 1];
  }

  void begin_sample(Stream& s, double timestamp_s) {
    if (!oldest_pending_) oldest_pending_ = Clock::now();
    s.pending += static_cast<char>(8);
    detail::append_f64(s.pending, timestamp_s);
    if (s.sample_count == 0) s.first_timestamp = timestamp_s;
    s.last_timestamp = timestamp_s;
  }

  void end_sample(Stream& s) {
    ++s.pending_count;
    ++s.sample_count;
    if (s.pending.size() >= options_.max_chunk_bytes) {
      std::string bytes;
      append_samples_chunk(bytes, static_cast<std::uint32_t>(&s - streams_.data() + 1), s);
      if (!options_.wall_clock) append_boundary(bytes);
      write(bytes);
    }
    flush_if_due();
  }

  template <typename I, typename T>
  static bool fits_integer(T value) {
    if constexpr (std::is_integral_v<T>) {
      if constexpr (std::is_signed_v<T>) {
        const auto v = static_cast<std::int64_t>(value);
        return v >= std::numeric_limits<I>::min() && v <= std::numeric_limits<I>::max();
      } else {
        return static_cast<std::uint64_t>(value) <= static_cast<std::uint64_t>(std::numeric_limits<I>::max());
      }
    } else {
      // -min is 2^(bits-1), exact in every floating type.
      return std::isfinite(value) && std::trunc(value) == value &&
             value >= static_cast<T>(std::numeric_limits<I>::min()) &&
             value < -static_cast<T>(std::numeric_limits<I>::min());
    }
  }

  template <typename T>
  static void append_value(std::string& out, XdfFormat format, T value) {
    const auto integral = [&](auto limit_type) {
      using I = decltype(limit_type);
      PRESENTPOSTURES_ASSERT(fits_integer<I>(value),
                             "value not an integer within range of the stream's format");
      using U = std::make_unsigned_t<I>;
      detail::append_le(out, static_cast<U>(static_cast<I>(value)));
    };
    switch (format) {
      case XdfFormat::float32:
        PRESENTPOSTURES_ASSERT(!(std::fabs(static_cast<double>(value)) > std::numeric_limits<float>::max()) ||
                                   std::isinf(static_cast<double>(value)),
                               "value beyond the float range in a float32 stream");
        detail::append_f32(out, static_cast<float>(value));
        break;
      case XdfFormat::double64: detail::append_f64(out, static_cast<double>(value)); break;
      case XdfFormat::int8: integral(std::int8_t{}); break;
      case XdfFormat::int16: integral(std::int16_t{}); break;
      case XdfFormat::int32: integral(std::int32_t{}); break;
      case XdfFormat::int64: integral(std::int64_t{}); break;
      case XdfFormat::string: PRESENTPOSTURES_ASSERT(false, "not a numeric format");
    }
  }

  static void append_chunk(std::string& out, XdfTag tag, const std::uint32_t* stream_id,
                           std::string_view content) {
    const std::uint64_t length = 2 + (stream_id != nullptr ? 4 : 0) + content.size();
    detail::append_varlen(out, length);
    detail::append_le(out, static_cast<std::uint16_t>(tag));
    if (stream_id != nullptr) detail::append_le(out, *stream_id);
    out.append(content);
  }

  static void append_samples_chunk(std::string& out, std::uint32_t stream_id, Stream& s) {
    if (s.pending_count == 0) return;
    std::string count;
    detail::append_varlen(count, s.pending_count);
    const std::uint64_t length = 2 + 4 + count.size() + s.pending.size();
    detail::append_varlen(out, length);
    detail::append_le(out, static_cast<std::uint16_t>(XdfTag::samples));
    detail::append_le(out, stream_id);
    out += count;
    out += s.pending;
    s.pending.clear();
    s.pending_count = 0;
  }

  static void append_boundary(std::string& out) {
    std::string content(xdf_boundary_uuid.begin(), xdf_boundary_uuid.end());
    append_chunk(out, XdfTag::boundary, nullptr, content);
  }

  void write(const std::string& bytes) {
    if (bytes.empty()) return;
    if (std::fwrite(bytes.data(), 1, bytes.size(), file_) != bytes.size())
      throw std::system_error(errno, std::generic_category(), "cannot write " + path_);
    bytes_written_ += bytes.size();
  }

  void flush_file(bool force_sync) {
    if (std::fflush(file_) != 0)
      throw std::system_error(errno, std::generic_category(), "cannot flush " + path_);
    const auto now = Clock::now();
    const bool sync_due = options_.fsync_interval >= std::chrono::nanoseconds::zero() &&
                          now - last_fsync_ >= options_.fsync_interval;
    if (force_sync || sync_due) {
#if defined(__unix__) || defined(__APPLE__)
      if (::fsync(fileno(file_)) != 0 && errno != EINVAL)
        throw std::system_error(errno, std::generic_category(), "cannot fsync " + path_);
#endif
      last_fsync_ = now;
    }
  }

  std::string path_;
  XdfWriterOptions options_;
  std::FILE* file_ = nullptr;
  std::vector<Stream> streams_;
  std::optional<Clock::time_point> oldest_pending_;
  Clock::time_point last_boundary_;
  Clock::time_point last_fsync_;
  std::uint64_t bytes_written_ = 0;
};

// ================================================================ reader ====

/// Caps that bound the reader's memory whatever the file says. A chunk is
/// read whole into one buffer, so memory is about max_chunk_bytes times a
/// small factor (decoded values take at most 8 bytes per encoded byte, and
/// a string value at most ~34 bytes per 2 encoded bytes).
struct XdfReaderLimits {
  std::uint64_t max_chunk_bytes = std::uint64_t{64} << 20;
  std::uint64_t max_xml_bytes = std::uint64_t{4} << 20;
  std::uint32_t max_streams = 4096;
  std::uint32_t max_channels = 1u << 16;
};

enum class XdfEnd {
  not_yet,    ///< more chunks may follow
  clean,      ///< the file ended at a chunk boundary
  truncated,  ///< the file ended inside a chunk (a crash while writing)
};

/// One decoded chunk. Only the fields of its tag are meaningful.
struct XdfChunk {
  XdfTag tag = XdfTag::boundary;
  std::uint64_t offset = 0;  ///< byte offset of the chunk's first byte
  std::uint64_t size = 0;    ///< bytes including the length fields
  std::uint32_t stream_id = 0;
  std::string xml;                        ///< file header, stream header, stream footer
  XmlFields fields;                       ///< text-only children of `<info>` (header, footer)
  const XdfStreamInfo* stream = nullptr;  ///< the stream's header (tags 3, 4, 6)

  // Samples: sample_count samples, each with a time stamp in seconds; a
  // sample without a stored stamp gets previous + 1/nominal_srate (the spec's
  // rule) and is counted in deduced_timestamps.
  std::size_t sample_count = 0;
  std::size_t deduced_timestamps = 0;
  std::vector<double> timestamps;
  std::vector<double> values;              ///< float32, double64, int8..int32, sample-major
  std::vector<std::int64_t> int64_values;  ///< int64 streams (exact), sample-major
  std::vector<std::string> strings;        ///< string streams, sample-major

  // ClockOffset
  double collection_time = 0.0;
  double offset_value = 0.0;
};

/// Streams through an XDF file chunk by chunk. The istream must be binary,
/// seekable (its size bounds every length field) and outlive the reader.
class XdfReader {
 public:
  XdfReader(std::istream& in, std::string source, XdfReaderLimits limits = {})
      : in_(in), source_(std::move(source)), limits_(limits) {
    in_.seekg(0, std::ios::end);
    const auto end = in_.tellg();
    in_.seekg(0, std::ios::beg);
    if (end < 0 || !in_) throw InputError(position(0), "cannot determine the size of the input");
    file_size_ = static_cast<std::uint64_t>(end);
    std::array<char, 4> magic{};
    const std::uint64_t got = read_up_to(magic.data(), 4);
    if (got == 0) throw InputError(position(0), "not an XDF file: empty");
    if (std::string_view(magic.data(), got) != std::string_view("XDF:", got))
      throw InputError(position(0), "not an XDF file: does not start with \"XDF:\"");
    if (got < 4) {
      end_ = XdfEnd::truncated;
      return;
    }
    offset_ = 4;
  }

  /// The next complete chunk, or nullptr at the end of the file (see end()).
  /// The chunk stays valid until the next call. Throws InputError for
  /// corrupt content; the chunks returned before stay valid data.
  const XdfChunk* next() {
    if (end_ != XdfEnd::not_yet) return nullptr;
    const std::uint64_t start = offset_;
    if (start == file_size_) return finish(XdfEnd::clean);
    // Chunk length: NumLengthBytes and the length.
    unsigned char head[9];
    if (read_up_to(reinterpret_cast<char*>(head), 1) < 1) return finish(XdfEnd::truncated);
    const unsigned length_bytes = head[0];
    if (length_bytes != 1 && length_bytes != 4 && length_bytes != 8)
      throw InputError(position(start), "corrupt chunk: length byte count " + std::to_string(length_bytes) +
                                            " is not 1, 4 or 8");
    if (read_up_to(reinterpret_cast<char*>(head + 1), length_bytes) < length_bytes)
      return finish(XdfEnd::truncated);
    std::uint64_t length = 0;
    if (length_bytes == 1)
      length = head[1];
    else if (length_bytes == 4)
      length = detail::load_le<std::uint32_t>(head + 1);
    else
      length = detail::load_le<std::uint64_t>(head + 1);
    const std::uint64_t content_start = start + 1 + length_bytes;
    if (length < 2)
      throw InputError(position(start), "corrupt chunk: length " + std::to_string(length) + " < 2");
    if (length > limits_.max_chunk_bytes)
      throw InputError(position(start), "corrupt chunk: length " + std::to_string(length) +
                                            " exceeds the limit of " +
                                            std::to_string(limits_.max_chunk_bytes) + " bytes");
    if (length > file_size_ - content_start) return finish(XdfEnd::truncated);
    buffer_.resize(static_cast<std::size_t>(length));
    if (read_up_to(reinterpret_cast<char*>(buffer_.data()), length) < length)
      return finish(XdfEnd::truncated);
    offset_ = content_start + length;

    detail::ByteCursor cursor(buffer_.data(), buffer_.size(), content_start, source_);
    const std::uint16_t tag = detail::load_le<std::uint16_t>(cursor.take(2, "the tag"));
    chunk_.offset = start;
    chunk_.size = offset_ - start;
    chunk_.stream = nullptr;
    chunk_.stream_id = 0;
    chunk_.xml.clear();
    chunk_.fields.clear();
    if (tag < 1 || tag > 6)
      throw InputError(position(content_start), "corrupt chunk: unknown tag " + std::to_string(tag));
    chunk_.tag = static_cast<XdfTag>(tag);
    if (!have_file_header_ && chunk_.tag != XdfTag::file_header)
      throw InputError(position(start), "the first chunk is not a FileHeader");
    switch (chunk_.tag) {
      case XdfTag::file_header: read_file_header(cursor); break;
      case XdfTag::stream_header: read_stream_header(cursor); break;
      case XdfTag::samples: read_samples(cursor); break;
      case XdfTag::clock_offset: read_clock_offset(cursor); break;
      case XdfTag::boundary: read_boundary(cursor); break;
      case XdfTag::stream_footer: read_stream_footer(cursor); break;
    }
    return &chunk_;
  }

  XdfEnd end() const { return end_; }
  /// Bytes consumed as complete chunks (the magic included): where reading
  /// stopped once end() != not_yet, else where the next chunk starts.
  std::uint64_t stopped_at() const { return offset_; }
  std::uint64_t file_size() const { return file_size_; }
  const std::string& source() const { return source_; }
  const XmlFields& file_header_fields() const { return file_header_fields_; }
  /// Streams whose header has been read, by stream id.
  const std::map<std::uint32_t, XdfStreamInfo>& streams() const { return streams_; }
  bool footer_seen(std::uint32_t stream_id) const { return footers_.count(stream_id) != 0; }

 private:
  InputPosition position(std::uint64_t at) const { return {source_, std::nullopt, std::nullopt, at}; }

  std::uint64_t read_up_to(char* out, std::uint64_t n) {
    in_.read(out, static_cast<std::streamsize>(n));
    const auto got = static_cast<std::uint64_t>(in_.gcount());
    if (got < n) in_.clear();
    return got;
  }

  const XdfChunk* finish(XdfEnd end) {
    end_ = end;
    return nullptr;
  }

  std::string_view xml_content(detail::ByteCursor& cursor) {
    const std::size_t n = cursor.remaining();
    if (n > limits_.max_xml_bytes) cursor.fail("XML of " + std::to_string(n) + " bytes exceeds the limit");
    const std::uint64_t at = cursor.offset();
    const auto* p = cursor.take(n, "XML");
    chunk_.xml.assign(reinterpret_cast<const char*>(p), n);
    // XML is UTF-8 here; invalid bytes would otherwise reach JSON reports and abort them.
    const std::size_t bad = invalid_utf8_offset(chunk_.xml);
    if (bad != std::string_view::npos) throw InputError(position(at + bad), "XML is not valid UTF-8");
    return chunk_.xml;
  }

  detail::XmlNode parse_info(detail::ByteCursor& cursor) {
    const std::uint64_t at = cursor.offset();
    detail::XmlNode root = detail::XmlParser(xml_content(cursor), source_, at).parse();
    if (root.name != "info")
      throw InputError(position(at), "XML root element is <" + root.name + ">, not <info>");
    return root;
  }

  void read_file_header(detail::ByteCursor& cursor) {
    if (have_file_header_) throw InputError(position(chunk_.offset), "a second FileHeader");
    const detail::XmlNode root = parse_info(cursor);
    chunk_.fields = detail::text_children(root);
    file_header_fields_ = chunk_.fields;
    have_file_header_ = true;
  }

  void read_stream_header(detail::ByteCursor& cursor) {
    chunk_.stream_id = cursor.u32("the stream id");
    const std::uint64_t at = cursor.offset();
    const detail::XmlNode root = parse_info(cursor);
    const auto fail = [&](const std::string& problem) {
      throw InputError(position(at), "stream " + std::to_string(chunk_.stream_id) + " header: " + problem);
    };
    XdfStreamInfo info;
    info.name = std::string(root.child_text("name").value_or(""));
    info.type = std::string(root.child_text("type").value_or(""));
    info.source_id = std::string(root.child_text("source_id").value_or(""));
    const auto format = parse_xdf_format(root.child_text("channel_format").value_or(""));
    if (!format) fail("missing or unknown <channel_format>");
    info.format = *format;
    const auto channels = detail::parse_uint_text(root.child_text("channel_count").value_or(""));
    if (!channels || *channels == 0 || *channels > limits_.max_channels)
      fail("<channel_count> missing or not in 1.." + std::to_string(limits_.max_channels));
    info.channel_count = static_cast<std::uint32_t>(*channels);
    const auto srate = detail::parse_double_text(root.child_text("nominal_srate").value_or("0"));
    if (!srate || !std::isfinite(*srate) || *srate < 0) fail("<nominal_srate> is not a finite number >= 0");
    info.nominal_srate = *srate;
    if (const detail::XmlNode* desc = root.child("desc")) {
      info.desc = detail::text_children(*desc);
      if (const detail::XmlNode* list = desc->child("channels")) {
        for (const auto& channel : list->children)
          if (channel.name == "channel")
            info.channel_labels.emplace_back(channel.child_text("label").value_or(""));
        if (info.channel_labels.size() != info.channel_count) info.channel_labels.clear();
      }
    }
    chunk_.fields = detail::text_children(root);
    const auto existing = streams_.find(chunk_.stream_id);
    if (existing == streams_.end()) {
      if (streams_.size() >= limits_.max_streams)
        fail("more than " + std::to_string(limits_.max_streams) + " streams");
    } else if (existing->second.format != info.format ||
               existing->second.channel_count != info.channel_count) {
      fail("repeated header changes the format or channel count");
    }
    XdfStreamInfo& stored = streams_[chunk_.stream_id];
    stored = std::move(info);
    chunk_.stream = &stored;
    last_timestamps_[chunk_.stream_id] = 0.0;
  }

  const XdfStreamInfo& known_stream(detail::ByteCursor& cursor) {
    const std::uint64_t at = cursor.offset();
    chunk_.stream_id = cursor.u32("the stream id");
    const auto it = streams_.find(chunk_.stream_id);
    if (it == streams_.end())
      throw InputError(position(at),
                       "stream " + std::to_string(chunk_.stream_id) + " has no StreamHeader before it");
    chunk_.stream = &it->second;
    return it->second;
  }

  void read_samples(detail::ByteCursor& cursor) {
    const XdfStreamInfo& info = known_stream(cursor);
    const std::uint64_t count = cursor.varlen("the sample count");
    const std::size_t value_bytes = xdf_value_bytes(info.format);
    // The smallest encoding of one sample bounds the count before any allocation.
    const std::uint64_t min_sample_bytes =
        1 + std::uint64_t{info.channel_count} * (value_bytes == 0 ? 2 : value_bytes);
    if (count > cursor.remaining() / min_sample_bytes)
      cursor.fail("sample count " + std::to_string(count) + " does not fit in the chunk");
    const auto n = static_cast<std::size_t>(count);
    const std::size_t values_total = n * info.channel_count;
    chunk_.sample_count = n;
    chunk_.deduced_timestamps = 0;
    chunk_.timestamps.clear();
    chunk_.values.clear();
    chunk_.int64_values.clear();
    chunk_.strings.clear();
    chunk_.timestamps.reserve(n);
    if (info.format == XdfFormat::string)
      chunk_.strings.reserve(values_total);
    else if (info.format == XdfFormat::int64)
      chunk_.int64_values.reserve(values_total);
    else
      chunk_.values.reserve(values_total);
    double& last = last_timestamps_[chunk_.stream_id];
    const double interval = info.nominal_srate > 0 ? 1.0 / info.nominal_srate : 0.0;
    for (std::size_t i = 0; i < n; ++i) {
      const std::uint64_t at = cursor.offset();
      const std::uint8_t stamp_bytes = cursor.u8("a sample");
      if (stamp_bytes == 8) {
        last = cursor.f64("a time stamp");
      } else if (stamp_bytes == 0) {
        last += interval;
        ++chunk_.deduced_timestamps;
      } else {
        throw InputError(position(at), "corrupt sample: time stamp byte count " +
                                           std::to_string(stamp_bytes) + " is not 0 or 8");
      }
      chunk_.timestamps.push_back(last);
      for (std::uint32_t c = 0; c < info.channel_count; ++c) {
        switch (info.format) {
          case XdfFormat::float32: {
            const std::uint32_t bits = cursor.u32("a value");
            float v = 0;
            std::memcpy(&v, &bits, sizeof v);
            chunk_.values.push_back(v);
            break;
          }
          case XdfFormat::double64: chunk_.values.push_back(cursor.f64("a value")); break;
          case XdfFormat::int8:
            chunk_.values.push_back(static_cast<std::int8_t>(cursor.u8("a value")));
            break;
          case XdfFormat::int16:
            chunk_.values.push_back(
                static_cast<std::int16_t>(detail::load_le<std::uint16_t>(cursor.take(2, "a value"))));
            break;
          case XdfFormat::int32:
            chunk_.values.push_back(static_cast<std::int32_t>(cursor.u32("a value")));
            break;
          case XdfFormat::int64:
            chunk_.int64_values.push_back(static_cast<std::int64_t>(cursor.u64("a value")));
            break;
          case XdfFormat::string: {
            const std::uint64_t bytes = cursor.varlen("a string length");
            if (bytes > cursor.remaining())
              cursor.fail("string of " + std::to_string(bytes) + " bytes exceeds the chunk");
            const auto* p = cursor.take(static_cast<std::size_t>(bytes), "a string");
            chunk_.strings.emplace_back(reinterpret_cast<const char*>(p), static_cast<std::size_t>(bytes));
            break;
          }
        }
      }
    }
    if (cursor.remaining() != 0)
      cursor.fail(std::to_string(cursor.remaining()) + " bytes left over after " + std::to_string(n) +
                  " samples");
  }

  void read_clock_offset(detail::ByteCursor& cursor) {
    known_stream(cursor);
    chunk_.collection_time = cursor.f64("the collection time");
    chunk_.offset_value = cursor.f64("the offset value");
    if (cursor.remaining() != 0) cursor.fail("ClockOffset chunk longer than 22 bytes");
  }

  void read_boundary(detail::ByteCursor& cursor) {
    const auto* p = cursor.take(16, "the boundary UUID");
    if (cursor.remaining() != 0 || !std::equal(xdf_boundary_uuid.begin(), xdf_boundary_uuid.end(), p))
      throw InputError(position(chunk_.offset), "corrupt Boundary chunk");
  }

  void read_stream_footer(detail::ByteCursor& cursor) {
    known_stream(cursor);
    chunk_.fields = detail::text_children(parse_info(cursor));
    footers_[chunk_.stream_id] = true;
  }

  std::istream& in_;
  std::string source_;
  XdfReaderLimits limits_;
  std::uint64_t file_size_ = 0;
  std::uint64_t offset_ = 0;
  XdfEnd end_ = XdfEnd::not_yet;
  bool have_file_header_ = false;
  XmlFields file_header_fields_;
  std::map<std::uint32_t, XdfStreamInfo> streams_;
  std::map<std::uint32_t, double> last_timestamps_;
  std::map<std::uint32_t, bool> footers_;
  std::vector<unsigned char> buffer_;
  XdfChunk chunk_;
};

}  // namespace presentpostures::io
