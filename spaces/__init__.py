"""The bundled variant specs and search spaces (installed as package data: ``fadnet_nas.spaces``)."""
