import os

# Tests mesh afresh: a mesh read back from the user's on-disk cache could
# hide a change of the mesher (the cache's own tests point it at tmp_path).
os.environ["PBD_VS_FEM_CACHE"] = "off"
