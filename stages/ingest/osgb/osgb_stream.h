// Reading an OSG binary (.osgb) scene with OpenSceneGraph's deserializers but through our own
// bounds-checked osgDB::InputIterator instead of the osgdb_osg plugin's BinaryInputIterator.
//
// OSG's binary reader trusts every length in the stream: a corrupted string length resized a
// std::string to gigabytes (tests/fuzz/known_failures/osgb), element counts reserve or resize
// vectors before a single element is read, and after a failed read OSG keeps looping over the
// count it read. Our iterator reads from the file's bytes in memory and throws at the first
// read past the end, and every length or count is checked against the bytes left before OSG
// allocates for it:
//  - strings and char arrays (readString, readCharArray);
//  - "count then {" (readArray, primitive sets, Group children, PagedLOD ranges, ...): an int
//    read just before a begin bracket may not exceed the bytes left;
//  - vector serializers (osg::*Array, DrawElements*, the lists of osg wrappers: binary
//    `u32 count` then elements): every RW_VECTOR serializer of the loaded wrappers is wrapped so
//    that its count is checked;
//  - inline images (decision, then a byte size, and for raw data a mipmap level count).
// Also refused with a clear error: compressed files and files with schema data (OSG would
// rewrite its global wrapper tables), classes outside the osg namespace (OSG would load their
// serializer plugins on demand), embedded images other than JPEG or PNG (OSG would hand their
// bytes to whichever image plugin the name's extension picks), and backward binary-bracket
// seeks. External image files named in the stream are never opened.
#pragma once

#include <osg/Node>
#include <osg/ref_ptr>

#include <string>

namespace citylod::osgb {

/// Wraps the RW_VECTOR serializers of every loaded OSG object wrapper (see above). Call once,
/// after the osg serializers are loaded and before any concurrent read.
void hardenOsgWrappers();

/// Reads the scene of an OSG binary file held in `bytes`. Null with `error` set on any problem
/// (the message says what and at which byte offset; the caller names the file). Thread-safe
/// once hardenOsgWrappers() has run.
osg::ref_ptr<osg::Node> readOsgbScene(const std::string& bytes, std::string& error);

}  // namespace citylod::osgb
