<?xml version="1.0" encoding="utf-8"?>
<!-- A mirror ball among emitting spheres under a dim sky: conductor with Mitsuba's default material
     ("none", a perfect mirror) tinted by specular_reflectance, area emitters on black BSDFs, a
     path tracer with a bounded depth set by a parameter. -->
<scene version="3.0.0">
    <default name="max_depth" value="3"/>

    <integrator type="path">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <float name="near_clip" value="0.5"/>
        <transform name="to_world">
            <lookat origin="0, 1, 6" target="0, 0.3, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="stratified">
            <integer name="sample_count" value="1"/>
            <boolean name="jitter" value="false"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="64"/>
            <integer name="height" value="48"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="black">
        <rgb name="reflectance" value="0"/>
    </bsdf>

    <shape type="sphere">
        <float name="radius" value="1"/>
        <bsdf type="conductor" id="mirror">
            <rgb name="specular_reflectance" value="0.9"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="-2" y="0.5" z="-1"/>
        <float name="radius" value="0.6"/>
        <ref id="black"/>
        <emitter type="area" id="red">
            <rgb name="radiance" value="0.9, 0.15, 0.1"/>
        </emitter>
    </shape>
    <shape type="sphere">
        <point name="center" x="2" y="0.4" z="-0.5"/>
        <float name="radius" value="0.5"/>
        <ref id="black"/>
        <emitter type="area" id="green">
            <rgb name="radiance" value="0.1, 0.8, 0.2"/>
        </emitter>
    </shape>

    <emitter type="constant">
        <rgb name="radiance" value="0.1, 0.12, 0.2"/>
    </emitter>
</scene>
