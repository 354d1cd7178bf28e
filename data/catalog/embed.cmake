file(READ ${IN} CONTENT)
file(WRITE ${OUT} "// Generated from data/catalog/catalog.json; do not edit.\nnamespace zsnav::data {\nextern const char* kEmbeddedCatalogJson;\nconst char* kEmbeddedCatalogJson = R\"zsnavcatalog(${CONTENT})zsnavcatalog\";\n}  // namespace zsnav::data\n")
