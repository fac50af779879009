# Minimal stand-in for ament_index_python so that the PyPI `xacro` can resolve
# $(find <pkg>) against package trees extracted (git archive) from the mirrored
# upstream repositories. PKG_ROOT holds one directory per package name.
import os
PKG_ROOT = os.environ.get("PKG_ROOT", "/tmp/pkgs")
class PackageNotFoundError(KeyError):
    pass
def get_package_share_directory(pkg):
    p = os.path.join(PKG_ROOT, pkg)
    if not os.path.isdir(p):
        raise PackageNotFoundError(pkg)
    return p
