/* main.c: the `nimbus` command: dispatches to its subcommands (render:
 * cli/run.c; view: viewer/; convert, info: volumes.c). */
#include <stdio.h>
#include <string.h>

#include "app.h"
#include "cli.h"
#if NB_HAVE_VIEWER
#include "viewer.h"
#endif

static const char usage[] =
    "usage: nimbus COMMAND [options]\n"
    "\n"
    "A SIMD, multithreaded CPU volume renderer.\n"
    "\n"
    "commands:\n"
    "  render     render one frame to a PNG or OpenEXR file (nimbus render --help)\n"
    "  view       an interactive window on the same scene options (nimbus view --help;\n"
    "             keys: H in the window)\n"
    "  convert    a volume between NRRD and OpenVDB (nimbus convert --help)\n"
    "  info       a volume's size, box, densities, occupancy and memory\n"
    "  version    the version, the kernels this CPU runs, the libraries (also --version)\n"
    "  help       this text\n";

static int version(void)
{
    printf("nimbus %s\nkernels this CPU runs:", nb_version());
    for (const char *const *k = nb_kernel_names() + 1; *k; k++) /* [0] is "auto" */
        if (nb_kernel_runs_here(*k))
            printf(" %s", *k);
    printf(" (auto: %s)\nbuilt with %s", nb_kernel_auto(), nb_built_with());
#if NB_HAVE_VIEWER
    printf("; the viewer with GLFW %s", nb_viewer_glfw_version());
#endif
    printf("\n");
    return 0;
}

int main(int argc, char **argv)
{
    if (argc < 2 || !strcmp(argv[1], "help") || !strcmp(argv[1], "--help") ||
        !strcmp(argv[1], "-h")) {
        fputs(usage, argc < 2 ? stderr : stdout);
        return argc < 2 ? 2 : 0;
    }
    if (!strcmp(argv[1], "version") || !strcmp(argv[1], "--version"))
        return version();
    if (!strcmp(argv[1], "render"))
        return nb_cli_render(argc - 1, argv + 1);
    if (!strcmp(argv[1], "convert"))
        return nb_app_convert(argc - 1, argv + 1);
    if (!strcmp(argv[1], "info"))
        return nb_app_info(argc - 1, argv + 1);
    if (!strcmp(argv[1], "view")) {
#if NB_HAVE_VIEWER
        return nb_viewer_main(argc - 1, argv + 1);
#else
        fprintf(stderr, "nimbus: this build has no viewer (GLFW was not found)\n");
        return 1;
#endif
    }
    fprintf(stderr, "nimbus: unknown command '%s' (see nimbus --help)\n", argv[1]);
    return 2;
}
