// Bounds-checked OSG binary reading; see osgb_stream.h.
#include "stages/ingest/osgb/osgb_stream.h"
#include "stages/ingest/osgb/osgb_file.h"

#include <osg/Endian>
#include <osg/Image>
#include <osg/Node>
#include <osgDB/Callbacks>
#include <osgDB/DataTypes>
#include <osgDB/ReaderWriter>
#include <osgDB/InputStream>
#include <osgDB/ObjectWrapper>
#include <osgDB/Options>
#include <osgDB/Registry>
#include <osgDB/Serializer>
#include <osgDB/StreamOperator>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cctype>
#include <cstdint>
#include <cstring>
#include <iterator>
#include <sstream>
#include <stdexcept>
#include <vector>

namespace citylod::osgb {

namespace {

constexpr std::uint32_t kHeaderLow = 0x6C910EA1u, kHeaderHigh = 0x1AFB4545u;

std::uint32_t swap32(std::uint32_t v) {
  return (v >> 24) | ((v >> 8) & 0xff00u) | ((v << 8) & 0xff0000u) | (v << 24);
}

/// Thrown by the iterator; unwinds through OSG's deserializer to readOsgbScene.
struct CorruptStream : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// InputStream with what the iterator and readOsgbScene check: the schema flag, the objects
/// read so far by id.
class Stream : public osgDB::InputStream {
 public:
  using InputStream::InputStream;
  bool usesSchema() const { return _useSchemaData; }
  const osg::Object* objectWithId(unsigned id) const {
    const auto it = _identifierMap.find(id);
    return it == _identifierMap.end() ? nullptr : it->second.get();
  }
};

class BoundedIterator;
thread_local BoundedIterator* tCurrent = nullptr;

class BoundedIterator final : public osgDB::InputIterator {
 public:
  BoundedIterator(const char* data, std::size_t size, std::size_t pos, int byteSwap)
      : data_(data), size_(size), pos_(pos) {
    _in = &okStream_;  // InputIterator::checkStream() looks at it; never fails
    setByteSwap(byteSwap);
  }

  std::size_t offset() const { return pos_; }
  /// The stack position reads start from (the deepest nesting is measured from it).
  void setStackBase(std::uintptr_t base) { stackBase_ = base; }
  std::size_t left() const { return size_ - pos_; }
  /// The next int or uint read is an element count (a vector serializer starts).
  void expectCount() { expectCount_ = true; }

  bool isBinary() const override { return true; }

  void readBool(bool& b) override {
    char c = 0;
    take(&c, 1, "bool");
    b = c != 0;
    other();
  }
  void readChar(char& c) override { take(&c, 1, "char"); other(); }
  void readSChar(signed char& c) override { take(&c, 1, "char"); other(); }
  void readUChar(unsigned char& c) override { take(&c, 1, "char"); other(); }
  void readShort(short& s) override { takeSwapped(&s, 2, "short"); other(); }
  void readUShort(unsigned short& s) override { takeSwapped(&s, 2, "short"); other(); }
  void readInt(int& i) override {
    std::uint32_t v = 0;
    takeSwapped(&v, 4, "int");
    std::memcpy(&i, &v, 4);
    integer(v, i < 0);
  }
  void readUInt(unsigned int& i) override {
    std::uint32_t v = 0;
    takeSwapped(&v, 4, "int");
    i = v;
    integer(v, false);
  }
  void readLong(long& l) override {
    std::int32_t v = 0;
    takeSwapped(&v, 4, "long");
    l = v;
    integer(std::uint32_t(v), v < 0);
  }
  void readULong(unsigned long& l) override {
    std::uint32_t v = 0;
    takeSwapped(&v, 4, "long");
    l = v;
    integer(v, false);
  }
  void readFloat(float& f) override { takeSwapped(&f, 4, "float"); other(); }
  void readDouble(double& d) override { takeSwapped(&d, 8, "double"); other(); }

  void readString(std::string& s) override {
    const std::size_t at = pos_;
    std::int32_t n = 0;
    takeSwapped(&n, 4, "string length");
    if (n < 0) fail(at, "negative string length " + std::to_string(n));
    if (std::size_t(n) > left())
      fail(at, "string of " + std::to_string(n) + " bytes, only " + std::to_string(left()) + " left in the file");
    s.assign(data_ + pos_, std::size_t(n));
    pos_ += std::size_t(n);
    expectCount_ = false;
    last_ = Last::String;
    if (property_ == "FileName") imageName_ = s;
    // InputStream::readImage creates an object of this class and static_casts it to osg::Image.
    if (property_ == "ClassName" && s != "osg::Image" && s != "osg::ImageSequence")
      fail(at, "unsupported image class \"" + printable(s) + "\"");
    lastString_ = s;
    property_.clear();
  }
  void readStream(std::istream& (*)(std::istream&)) override {}
  void readBase(std::ios_base& (*)(std::ios_base&)) override {}

  void readGLenum(osgDB::ObjectGLenum& value) override {
    std::uint32_t e = 0;
    takeSwapped(&e, 4, "GLenum");
    value.set(GLenum(e));
    other();
  }
  void readProperty(osgDB::ObjectProperty& prop) override {
    int value = 0;
    if (prop._mapProperty) {
      takeSwapped(&value, 4, "property");
      other();
    }
    prop.set(value);
    property_ = prop._name;
    // InputStream::readArray / readPrimitiveSet (files before version 112): the mapped type
    // property comes before "count {"; the element size makes the count check exact, so the
    // resize OSG does first never exceeds what the file can fill.
    if (prop._mapProperty && prop._name == "ArrayType") listElement_ = arrayElementSize(value);
    if (prop._mapProperty && prop._name == "PrimitiveType" && value >= osgDB::ID_DRAWARRAY_LENGTH &&
        value <= osgDB::ID_DRAWELEMENTS_UINT)
      listElement_ = value == osgDB::ID_DRAWELEMENTS_UBYTE ? 1 : value == osgDB::ID_DRAWELEMENTS_USHORT ? 2 : 4;
    if (property_ == "WriteHint") {
      imageInts_ = 0;
      imageDecision_ = -1;
    }
  }
  void readMark(osgDB::ObjectMark& mark) override {
    if (mark._name == "{") {
      // Every nested object is a recursion inside OSG's reader: bound the stack it may use.
      const auto here = reinterpret_cast<std::uintptr_t>(__builtin_frame_address(0));
      if (stackBase_ > here && stackBase_ - here > kMaxStack)
        fail(pos_, "objects nested too deeply (over " + std::to_string(kMaxStack / 1024) + " KiB of stack)");
      // OSG writes "count {" before every list it then reads element by element (or resizes to).
      const std::uint64_t element = listElement_ > 0 ? listElement_ : 1;
      listElement_ = 0;
      if (last_ == Last::Int && std::uint64_t(lastInt_) * element > left())
        fail(pos_, "element count " + std::to_string(lastInt_) + " (" + std::to_string(element) +
                       " bytes each) larger than the " + std::to_string(left()) + " bytes left in the file");
      if (last_ == Last::String && lastString_.find("::") != std::string::npos && lastString_.rfind("osg::", 0) != 0)
        fail(pos_, "unsupported class \"" + printable(lastString_) + "\" (only osg:: classes are read)");
      if (_supportBinaryBrackets) {
        // The block size counts from its own first byte; 64-bit from file version 149 on.
        const std::size_t begin = pos_;
        std::uint64_t block = 0;
        if (getInputStream() != nullptr && getInputStream()->getFileVersion() > 148) {
          takeSwapped(&block, 8, "block size");
        } else {
          std::int32_t b32 = 0;
          takeSwapped(&b32, 4, "block size");
          if (b32 < 0) fail(begin, "negative binary block size " + std::to_string(b32));
          block = std::uint64_t(b32);
        }
        begins_.push_back(begin);
        blocks_.push_back(block);
      }
    } else if (mark._name == "}" && _supportBinaryBrackets && !begins_.empty()) {
      begins_.pop_back();
      blocks_.pop_back();
    }
    last_ = mark._name == "{" ? Last::Mark : Last::Other;
  }
  void readCharArray(char* s, unsigned int size) override {
    if (size > 0) take(s, size, "byte array");
    other();
  }
  void readWrappedString(std::string& str) override { readString(str); }

  void advanceToCurrentEndBracket() override {
    if (!_supportBinaryBrackets || begins_.empty()) return;
    const std::size_t begin = begins_.back();
    const std::uint64_t block = blocks_.back();
    begins_.pop_back();
    blocks_.pop_back();
    // Only forward: a block ending before the current position would make OSG read the same
    // bytes again, possibly for ever.
    if (block > size_ - begin || begin + block < pos_)
      fail(begin, "binary block size " + std::to_string(block) + " points outside the object being read");
    pos_ = begin + std::size_t(block);
  }

 private:
  enum class Last { Other, Int, String, Mark };

  [[noreturn]] void fail(std::size_t at, const std::string& what) const {
    throw CorruptStream(what + " at byte " + std::to_string(at));
  }

  void take(void* out, std::size_t n, const char* what) {
    if (n > left())
      fail(pos_, std::string("truncated: ") + what + " of " + std::to_string(n) + " bytes, only " +
                     std::to_string(left()) + " left in the file");
    std::memcpy(out, data_ + pos_, n);
    pos_ += n;
  }
  template <typename T>
  void takeSwapped(T* out, std::size_t n, const char* what) {
    take(out, n, what);
    if (_byteSwap) osg::swapBytes(reinterpret_cast<char*>(out), static_cast<unsigned int>(n));
  }

  /// Bytes per element of InputStream::readArray's array types (osgDB/DataTypes ID_*_ARRAY).
  static unsigned arrayElementSize(int id) {
    static constexpr unsigned kSize[] = {1, 1, 2, 2, 4, 4, 4, 8, 2, 3, 4, 4, 4, 6, 8, 8, 12,
                                         16, 16, 24, 32, 2, 3, 4, 6, 8, 8, 12, 16, 8, 12, 16, 8, 8};
    return id >= 0 && std::size_t(id) < std::size(kSize) ? kSize[id] : 0;
  }

  void other() {
    expectCount_ = false;
    last_ = Last::Other;
    property_.clear();
  }

  void integer(std::uint32_t v, bool negative) {
    const std::size_t at = pos_ - 4;
    // An object id: readObject reads it after "{", readImage after the image's class name (or
    // its serializer's bool). readImage static_casts an object it already has under that id to
    // osg::Image, whatever it is.
    if (property_ == "UniqueID" && getInputStream() != nullptr) {
      const osg::Object* known = static_cast<const Stream*>(getInputStream())->objectWithId(v);
      if (last_ != Last::Mark && known != nullptr && dynamic_cast<const osg::Image*>(known) == nullptr)
        fail(at, "image id " + std::to_string(v) + " refers to a " + known->className() + ", not an image");
      // readObject returns the object it already has under that id: a node without parents is
      // still being read (an ancestor) or the root, and reusing it makes the graph a cycle (OSG
      // and any traversal would recurse for ever). Nodes shared by finished parents are fine.
      const auto* node = dynamic_cast<const osg::Node*>(known);
      if (last_ == Last::Mark && node != nullptr && node->getNumParents() == 0)
        fail(at, "node id " + std::to_string(v) + " refers to a node that contains it (a cycle)");
    }
    if (expectCount_) {
      expectCount_ = false;
      if (negative || v > left())
        fail(at, "element count " + std::to_string(v) + " larger than the " + std::to_string(left()) +
                     " bytes left in the file");
    }
    // Inline image (InputStream::readImage): WriteHint, then writeHint, decision and, for an
    // inline file, its byte size; for inline data 9 ints of format, the byte size, the data,
    // then the number of mipmap levels (u32 each).
    if (imageInts_ >= 0) {
      ++imageInts_;
      if (imageInts_ == 2) {
        imageDecision_ = int(v);
        if (imageDecision_ == osgDB::IMAGE_INLINE_FILE) checkEmbeddedImageName(at);
        if (imageDecision_ != osgDB::IMAGE_INLINE_FILE && imageDecision_ != osgDB::IMAGE_INLINE_DATA) imageInts_ = -1;
      } else if ((imageDecision_ == osgDB::IMAGE_INLINE_FILE && imageInts_ == 3) ||
                 (imageDecision_ == osgDB::IMAGE_INLINE_DATA && imageInts_ == 12)) {
        if (v > left())
          fail(at, "embedded image of " + std::to_string(v) + " bytes, only " + std::to_string(left()) +
                       " left in the file");
        if (imageDecision_ == osgDB::IMAGE_INLINE_FILE) {
          // Its bytes come next; checked here, before OSG allocates their buffer.
          imageInts_ = -1;
          checkEmbeddedImageHeader(at, reinterpret_cast<const std::uint8_t*>(data_ + pos_), v);
        }
      } else if (imageDecision_ == osgDB::IMAGE_INLINE_DATA && imageInts_ == 13) {
        if (std::uint64_t(v) * 4 > left())
          fail(at, "image mipmap level count " + std::to_string(v) + " larger than the file");
        imageInts_ = -1;
      }
    }
    last_ = Last::Int;
    lastInt_ = v;
    property_.clear();
  }

  void checkEmbeddedImageName(std::size_t at) const {
    const auto dot = imageName_.find_last_of('.');
    std::string ext = dot == std::string::npos ? std::string() : imageName_.substr(dot + 1);
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    if (ext != "jpg" && ext != "jpeg" && ext != "png")
      fail(at, "embedded image \"" + printable(imageName_) + "\" is not JPEG or PNG (by its name)");
  }

  /// OSG's image plugins allocate the decoded size the header declares before decoding: an
  /// embedded JPEG or PNG declaring more than kMaxImageSide per side or kMaxImagePixels is
  /// refused here (the configured maxTextureSize is checked on the decoded images later).
  void checkEmbeddedImageHeader(std::size_t at, const std::uint8_t* d, std::size_t n) const {
    constexpr std::uint64_t kMaxImageSide = 32768, kMaxImagePixels = std::uint64_t(1) << 28;
    std::uint32_t w = 0, h = 0;
    std::uint8_t channels = 0;
    bool known = false;
    static constexpr std::uint8_t kPng[8] = {0x89, 'P', 'N', 'G', 0x0d, 0x0a, 0x1a, 0x0a};
    if (n >= 24 && std::memcmp(d, kPng, 8) == 0) {
      auto be32 = [&](std::size_t i) {
        return std::uint32_t(d[i]) << 24 | std::uint32_t(d[i + 1]) << 16 | std::uint32_t(d[i + 2]) << 8 | d[i + 3];
      };
      w = be32(16);
      h = be32(20);
      known = true;
    } else {
      known = jpegInfo(d, n, w, h, channels);
    }
    if (known && (w > kMaxImageSide || h > kMaxImageSide || std::uint64_t(w) * h > kMaxImagePixels))
      fail(at, "embedded image \"" + printable(imageName_) + "\" declares " + std::to_string(w) + "x" +
                   std::to_string(h) + " pixels (more than OSG is let decode)");
  }

  static std::string printable(const std::string& s) {
    std::string out;
    for (char c : s.substr(0, 80)) out += (c >= 0x20 && c < 0x7f) ? c : '?';
    return out;
  }

  const char* data_;
  std::size_t size_, pos_;
  std::istringstream okStream_;
  std::vector<std::size_t> begins_;
  std::vector<std::uint64_t> blocks_;
  bool expectCount_ = false;
  Last last_ = Last::Other;
  std::uint32_t lastInt_ = 0;
  std::string lastString_, property_, imageName_;
  int imageInts_ = -1, imageDecision_ = -1;
  unsigned listElement_ = 0;
  std::uintptr_t stackBase_ = 0;
  static constexpr std::uintptr_t kMaxStack = 512 * 1024;  // element size of the list whose "count {" comes next; 0: unknown
};

/// Sets the current iterator of this thread for the duration of one read.
struct CurrentIterator {
  explicit CurrentIterator(BoundedIterator* it) { tCurrent = it; }
  ~CurrentIterator() { tCurrent = nullptr; }
  CurrentIterator(const CurrentIterator&) = delete;
  CurrentIterator& operator=(const CurrentIterator&) = delete;
};

/// A vector serializer (binary: u32 count, then the elements; OSG reserves the count first)
/// whose count the current iterator checks against the bytes left.
class CountedSerializer final : public osgDB::BaseSerializer {
 public:
  explicit CountedSerializer(osgDB::BaseSerializer* inner) : BaseSerializer(inner->getUsage()), inner_(inner) {
    // The version range is protected in BaseSerializer; reachable through a member pointer.
    constexpr int BaseSerializer::*first = &CountedSerializer::_firstVersion;
    constexpr int BaseSerializer::*last = &CountedSerializer::_lastVersion;
    _firstVersion = inner->*first;
    _lastVersion = inner->*last;
  }
  bool set(osg::Object& object, void* value) override { return inner_->set(object, value); }
  bool get(const osg::Object& object, void* value) override { return inner_->get(object, value); }
  bool read(osgDB::InputStream& is, osg::Object& obj) override {
    if (tCurrent != nullptr && is.isBinary()) tCurrent->expectCount();
    return inner_->read(is, obj);
  }
  bool write(osgDB::OutputStream& os, const osg::Object& obj) override { return inner_->write(os, obj); }
  const std::string& getName() const override { return inner_->getName(); }
  osgDB::IntLookup* getIntLookup() override { return inner_->getIntLookup(); }

 private:
  osg::ref_ptr<osgDB::BaseSerializer> inner_;
};

/// Never opens a file named in the stream (external images, proxies).
struct NoExternalFiles : osgDB::ReadFileCallback {
  osgDB::ReaderWriter::ReadResult readImage(const std::string&, const osgDB::Options*) override {
    return osgDB::ReaderWriter::ReadResult::FILE_NOT_HANDLED;
  }
  osgDB::ReaderWriter::ReadResult readNode(const std::string&, const osgDB::Options*) override {
    return osgDB::ReaderWriter::ReadResult::FILE_NOT_HANDLED;
  }
  osgDB::ReaderWriter::ReadResult readObject(const std::string&, const osgDB::Options*) override {
    return osgDB::ReaderWriter::ReadResult::FILE_NOT_HANDLED;
  }
};


/// Decodes the JPEGs embedded in .osgb files (InputStream::readImage hands their bytes to the
/// ReaderWriter of the name's extension) with OpenCV instead of OSG's jpeg plugin, which leaks
/// its whole decode buffer on every corrupt JPEG (found by the osgb fuzzer: its RSS grew by
/// gigabytes). Same result as the plugin: 8-bit RGB or luminance, row 0 at the bottom.
class JpegReader final : public osgDB::ReaderWriter {
 public:
  JpegReader() {
    supportsExtension("jpg", "JPEG (citylod, OpenCV)");
    supportsExtension("jpeg", "JPEG (citylod, OpenCV)");
  }
  const char* className() const override { return "citylod embedded JPEG reader"; }
  ReadResult readImage(const std::string&, const osgDB::Options*) const override {
    return ReadResult::FILE_NOT_HANDLED;  // external files are never read
  }
  ReadResult readImage(std::istream& in, const osgDB::Options*) const override {
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (bytes.empty()) return ReadResult::ERROR_IN_READING_FILE;
    cv::Mat raw(1, int(bytes.size()), CV_8UC1, bytes.data());
    cv::Mat img;
    try {
      img = cv::imdecode(raw, cv::IMREAD_UNCHANGED);
    } catch (const cv::Exception&) {
      return ReadResult::ERROR_IN_READING_FILE;
    }
    if (img.empty() || img.depth() != CV_8U || (img.channels() != 1 && img.channels() != 3))
      return ReadResult::ERROR_IN_READING_FILE;
    if (img.channels() == 3) cv::cvtColor(img, img, cv::COLOR_BGR2RGB);
    cv::flip(img, img, 0);
    osg::ref_ptr<osg::Image> out = new osg::Image;
    const GLenum format = img.channels() == 3 ? GL_RGB : GL_LUMINANCE;
    out->allocateImage(img.cols, img.rows, 1, format, GL_UNSIGNED_BYTE);
    if (out->data() == nullptr) return ReadResult::ERROR_IN_READING_FILE;
    for (int r = 0; r < img.rows; ++r)
      std::memcpy(out->data(0, unsigned(r)), img.ptr(r), std::size_t(img.cols) * std::size_t(img.channels()));
    out->setInternalTextureFormat(GLint(format));
    return out.release();
  }
};

}  // namespace

void hardenOsgWrappers() {
  // Embedded JPEGs: ours first, OSG's jpeg plugin out of the list.
  auto* reg = osgDB::Registry::instance();
  std::vector<osgDB::ReaderWriter*> jpegPlugins;
  for (const auto& rw : reg->getReaderWriterList())
    if (rw.valid() && dynamic_cast<JpegReader*>(rw.get()) == nullptr &&
        (rw->acceptsExtension("jpg") || rw->acceptsExtension("jpeg")))
      jpegPlugins.push_back(rw.get());
  for (auto* rw : jpegPlugins) reg->removeReaderWriter(rw);
  reg->addReaderWriter(new JpegReader);

  auto* wm = osgDB::Registry::instance()->getObjectWrapperManager();
  for (auto& entry : wm->getWrapperMap()) {
    osgDB::ObjectWrapper* wrapper = entry.second.get();
    if (wrapper == nullptr) continue;
    auto& serializers = wrapper->getSerializerList();
    const auto& types = wrapper->getTypeList();
    for (std::size_t i = 0; i < serializers.size() && i < types.size(); ++i)
      if (types[i] == osgDB::BaseSerializer::RW_VECTOR && serializers[i].valid() &&
          dynamic_cast<CountedSerializer*>(serializers[i].get()) == nullptr)
        serializers[i] = new CountedSerializer(serializers[i].get());
  }
}

osg::ref_ptr<osg::Node> readOsgbScene(const std::string& bytes, std::string& error) {
  if (bytes.size() < 8) {
    error = "file too short for an OSG binary (" + std::to_string(bytes.size()) + " bytes)";
    return nullptr;
  }
  std::uint32_t low = 0, high = 0;
  std::memcpy(&low, bytes.data(), 4);
  std::memcpy(&high, bytes.data() + 4, 4);
  int byteSwap = 0;
  if (low == swap32(kHeaderLow) && high == swap32(kHeaderHigh)) byteSwap = 1;
  else if (low != kHeaderLow || high != kHeaderHigh) {
    error = "not an OSG binary file (bad magic number)";
    return nullptr;
  }
  osg::ref_ptr<osgDB::Options> opts = new osgDB::Options;
  opts->setObjectCacheHint(osgDB::Options::CACHE_NONE);
  opts->setReadFileCallback(new NoExternalFiles);
  osg::ref_ptr<BoundedIterator> it = new BoundedIterator(bytes.data(), bytes.size(), 8, byteSwap);
  CurrentIterator current(it.get());
  it->setStackBase(reinterpret_cast<std::uintptr_t>(__builtin_frame_address(0)));
  auto streamError = [](const Stream& is) {
    const osgDB::InputException* e = is.getException();
    return e->getError() + (e->getField().empty() ? std::string() : " (in " + e->getField() + ")");
  };
  try {
    // The header's type word, read here: start() casts any value to its enum.
    std::uint32_t type = 0;
    if (bytes.size() >= 12) std::memcpy(&type, bytes.data() + 8, 4);
    if (byteSwap) type = swap32(type);
    if (type != osgDB::InputStream::READ_SCENE && type != osgDB::InputStream::READ_OBJECT) {
      error = "OSG binary file does not hold a scene (type " + std::to_string(type) + ")";
      return nullptr;
    }
    Stream is(opts.get());
    (void)is.start(it.get());
    if (is.getException()) {
      error = "OpenSceneGraph: " + streamError(is);
      return nullptr;
    }
    if (is.usesSchema()) {
      error = "OSG binary files with schema data are not supported";
      return nullptr;
    }
    // decompress() would read the compressor name and hand the rest of the file to that
    // decompressor with no bound on its output; only uncompressed files ("0") are read.
    std::string compressor;
    it->readString(compressor);
    if (compressor != "0") {
      error = "compressed OSG binary files are not supported (compressor \"" + compressor.substr(0, 40) + "\")";
      return nullptr;
    }
    osg::ref_ptr<osg::Object> obj = is.readObject();
    if (is.getException()) {
      error = "OpenSceneGraph: " + streamError(is);
      return nullptr;
    }
    osg::ref_ptr<osg::Node> node = dynamic_cast<osg::Node*>(obj.get());
    if (!node) {
      error = obj ? std::string("the root object is a ") + obj->className() + ", not a scene node"
                  : "no root object (unsupported or missing class)";
      return nullptr;
    }
    return node;
  } catch (const CorruptStream& e) {
    error = std::string("corrupt OSG binary: ") + e.what();
  } catch (const std::exception& e) {
    error = std::string("OpenSceneGraph failed reading the file: ") + e.what();
  }
  return nullptr;
}

}  // namespace citylod::osgb
