# -*- mode: python ; coding: utf-8 -*-
# PyInstaller build of the sketchanim application: `pyinstaller pyinstaller.spec`.
# Minimal until the packaging issue: a one-folder bundle of the command line entry point.
# (No --strip: it breaks numpy's OpenBLAS; see shared/ENVIRONMENT.md.)
from PyInstaller.utils.hooks import collect_data_files

a = Analysis(
    ["sketchanim/__main__.py"],
    pathex=[],
    datas=collect_data_files("sketchanim") + collect_data_files("sketchanim.assets"),
    hiddenimports=["sketchanim.commands.inspect", "sketchanim.storage.starter"],
    excludes=["tkinter"],
)
pyz = PYZ(a.pure)
exe = EXE(pyz, a.scripts, [], exclude_binaries=True, name="sketchanim", console=True)
coll = COLLECT(exe, a.binaries, a.datas, name="sketchanim")
