/*
 * A few checking helpers for the C test programs: CHECK(condition, "what") records a
 * failure with its line and goes on; test_summary() prints the count and gives the exit
 * status. Host only.
 */
#ifndef TEST_UTIL_H
#define TEST_UTIL_H

#include <stdio.h>

static unsigned test_checks;
static unsigned test_failures;

#define CHECK(cond, what)                                                                  \
    do {                                                                                   \
        test_checks++;                                                                     \
        if (!(cond)) {                                                                     \
            test_failures++;                                                               \
            fprintf(stderr, "%s:%d: %s: FAILED: %s (%s)\n", __FILE__, __LINE__, __func__,  \
                    what, #cond);                                                          \
        }                                                                                  \
    } while (0)

static inline int test_summary(const char *name)
{
    printf("%s: %u checks, %u failed\n", name, test_checks, test_failures);
    return test_failures ? 1 : 0;
}

#endif
