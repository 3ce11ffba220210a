#include <gtest/gtest.h>

#include <string>
#include <thread>

#include "engine/core/world.h"

namespace mb {
namespace {

struct Mass { static constexpr const char* kName = "Mass"; double value = 0; };
struct Tag { static constexpr const char* kName = "Tag"; int id = 0; };
struct Absent1 { static constexpr const char* kName = "Absent1"; };
struct Absent2 { static constexpr const char* kName = "Absent2"; };
struct Absent3 { static constexpr const char* kName = "Absent3"; };

TEST(World, HandlesCarryGenerationsSoStaleHandlesAreRefused) {
  World w;
  const Entity a = w.create("a");
  w.add(a, Mass{2.0});
  w.destroy(a);
  EXPECT_FALSE(w.alive(a));
  const Entity b = w.create("b");
  EXPECT_EQ(b.index, a.index);        // the slot is reused...
  EXPECT_NE(b.generation, a.generation);  // ...with a new generation
  EXPECT_EQ(w.get<Mass>(a), nullptr);
  EXPECT_EQ(w.get<Mass>(b), nullptr);  // components died with their entity
  EXPECT_THROW(w.add(a, Mass{}), std::logic_error);
}

TEST(World, StoresAreDenseAndStayConsistentAfterRemoval) {
  World w;
  std::vector<Entity> es;
  for (int i = 0; i < 5; ++i) {
    es.push_back(w.create());
    w.add(es.back(), Tag{i});
  }
  w.destroy(es[1]);
  w.destroy(es[3]);
  ASSERT_EQ(w.all<Tag>().size(), 3u);
  for (int i : {0, 2, 4}) EXPECT_EQ(w.require<Tag>(es[i]).id, i);
  const auto& owners = w.owners<Tag>();
  for (std::size_t n = 0; n < owners.size(); ++n) EXPECT_EQ(w.require<Tag>(owners[n]).id, w.all<Tag>()[n].id);
  EXPECT_THROW(w.add(es[0], Tag{}), std::logic_error);  // one component of a type per entity
}

// all<T>() and owners<T>() of a type the world has no component of are empty and leave the world as it
// was, so systems may call them while others read the world (the step graph runs independent systems at
// once). They used to create T's store, writing the table of stores that a concurrent get() reads: under
// ThreadSanitizer (the tsan pass of scripts/sanitize.sh) this test reported that race, as the step of the
// burning and coupled scenes did.
TEST(World, LookingUpAbsentComponentTypesWritesNothingWhileAnotherThreadReadsConcurrently) {
  World w;
  const Entity e = w.create("e");
  w.add(e, Mass{3.0});
  double sum = 0;
  std::thread reader([&] {
    for (int i = 0; i < 2000; ++i) sum += w.require<Mass>(e).value;
  });
  EXPECT_TRUE(w.owners<Absent1>().empty());
  EXPECT_TRUE(w.all<Absent2>().empty());
  EXPECT_TRUE(w.owners<Absent3>().empty());
  EXPECT_TRUE(w.all<Absent3>().empty());
  reader.join();
  EXPECT_EQ(sum, 6000.0);
  EXPECT_STREQ(w.componentName(componentId<Absent1>()), "?") << "a look-up created the store";
  EXPECT_STREQ(w.componentName(componentId<Absent2>()), "?");
  EXPECT_STREQ(w.componentName(componentId<Mass>()), "Mass");
  // A store made later by add() is found as before.
  w.add(e, Absent1{});
  EXPECT_EQ(w.owners<Absent1>().size(), 1u);
}

}  // namespace
}  // namespace mb
