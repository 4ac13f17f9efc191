/* nimbus_test.h: hooks for the test suite; not for applications. */
#ifndef NIMBUS_TEST_H
#define NIMBUS_TEST_H

/* Makes the n-th library allocation from now fail (n >= 1); 0: off. */
void nb_alloc_fail_at(long n);

#endif
